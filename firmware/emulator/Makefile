# Builds the kappa simavr harness: $(BUILD)/kappa-simavr
# Needs: gcc, libsimavr-dev (apt-get install -y gcc-avr avr-libc binutils-avr simavr libsimavr-dev)
HERE  := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD ?= $(HERE)build
CC    = gcc
CFLAGS ?= -O2 -std=gnu99 -Wall -Wextra -Wno-unused-parameter -Wno-missing-field-initializers
SIMAVR_INC ?= /usr/include/simavr

.PHONY: all clean
all: $(BUILD)/kappa-simavr

$(BUILD)/kappa-simavr: $(HERE)harness.c $(HERE)Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -I$(SIMAVR_INC) $< -lsimavr -lutil -o $@

clean:
	rm -rf $(BUILD)
