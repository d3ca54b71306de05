# Builds the kappa simavr harness: $(BUILD)/kappa-simavr
# Needs: gcc, libsimavr-dev (apt-get install -y gcc-avr avr-libc binutils-avr simavr libsimavr-dev)
HERE  := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD ?= $(HERE)build
CC    = gcc
CFLAGS ?= -O2 -std=gnu99 -Wall -Wextra -Wno-unused-parameter -Wno-missing-field-initializers
SIMAVR_INC ?= /usr/include/simavr

.PHONY: all clean
all: $(BUILD)/kappa-simavr

# plant_link.c: full-peripheral runs (the plant on the host, through the pins)
$(BUILD)/kappa-simavr: $(HERE)harness.c $(HERE)plant_link.c $(HERE)plant_link.h $(HERE)Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -I$(SIMAVR_INC) $(HERE)harness.c $(HERE)plant_link.c -lsimavr -lutil -o $@

clean:
	rm -rf $(BUILD)
