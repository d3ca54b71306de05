# libFuzzer target for the firmware's frame parser, built for the host:
#   make -C firmware/fuzz [BUILD=dir]   -> $(BUILD)/fuzz_frame
#   $(BUILD)/fuzz_frame -runs=1000000 -max_len=160    (what tests/test_firmware_fuzz.py runs)
# Needs Debian's clang and libfuzzer-14-dev (apt-get install -y clang libfuzzer-14-dev).
HERE   := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD  ?= $(abspath $(HERE)../../build/fuzz)
SRC    := $(abspath $(HERE)../src)
FUZZ_CC ?= clang
CFLAGS := -g -O1 -std=c99 -Wall -Wextra -Werror -fsanitize=fuzzer,address,undefined \
          -fno-sanitize-recover=all -I$(SRC)

.PHONY: all clean
all: $(BUILD)/fuzz_frame

$(BUILD)/fuzz_frame: $(HERE)fuzz_frame.c $(SRC)/frame.c $(SRC)/cobs.c $(SRC)/frame.h $(SRC)/cobs.h \
                     $(SRC)/crc16.h $(SRC)/kappa_protocol.h $(HERE)Makefile
	@mkdir -p $(BUILD)
	$(FUZZ_CC) $(CFLAGS) $(HERE)fuzz_frame.c $(SRC)/frame.c $(SRC)/cobs.c -o $@

clean:
	rm -rf $(BUILD)
