# libFuzzer target for the firmware's frame parser, built for the host:
#   make -C firmware/fuzz [BUILD=dir]   -> $(BUILD)/fuzz_frame
#   make -C firmware/fuzz run [RUNS=n]  -> n inputs (default 10^7: `make fuzz` at the top), the
#                                          corpus kept in $(BUILD)/corpus, a finding in
#                                          $(BUILD)/artifacts and a non-zero exit
#   $(BUILD)/fuzz_frame -runs=1000000 -max_len=160    (what tests/firmware/test_build.py runs)
# Needs Debian's clang and libfuzzer-14-dev (apt-get install -y clang libfuzzer-14-dev).
HERE   := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD  ?= $(abspath $(HERE)../../build/fuzz)
SRC    := $(abspath $(HERE)../src)
FUZZ_CC ?= clang
CFLAGS := -g -O1 -std=c99 -Wall -Wextra -Werror -fsanitize=fuzzer,address,undefined \
          -fno-sanitize-recover=all -I$(SRC)

RUNS   ?= 10000000

.PHONY: all run clean
all: $(BUILD)/fuzz_frame

$(BUILD)/fuzz_frame: $(HERE)fuzz_frame.c $(SRC)/frame.c $(SRC)/cobs.c $(SRC)/frame.h $(SRC)/cobs.h \
                     $(SRC)/crc16.h $(SRC)/kappa_protocol.h $(HERE)Makefile
	@mkdir -p $(BUILD)
	$(FUZZ_CC) $(CFLAGS) $(HERE)fuzz_frame.c $(SRC)/frame.c $(SRC)/cobs.c -o $@

# libFuzzer exits non-zero on a crash, a sanitizer report, a leak or a timeout (-timeout s per input)
run: $(BUILD)/fuzz_frame
	@mkdir -p $(BUILD)/corpus $(BUILD)/artifacts
	$(BUILD)/fuzz_frame -runs=$(RUNS) -max_len=160 -seed=1 -timeout=10 -print_final_stats=1 \
	    -artifact_prefix=$(BUILD)/artifacts/ $(BUILD)/corpus

clean:
	rm -rf $(BUILD)
