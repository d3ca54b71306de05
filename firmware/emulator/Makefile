# Builds the kappa simavr harness: $(BUILD)/kappa-simavr
# Needs: gcc, libsimavr-dev (apt-get install -y gcc-avr avr-libc binutils-avr simavr libsimavr-dev)
HERE  := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD ?= $(HERE)build
CC    = gcc
CFLAGS ?= -O2 -std=gnu99 -Wall -Wextra -Wno-unused-parameter -Wno-missing-field-initializers
SIMAVR_INC ?= /usr/include/simavr

.PHONY: all clean
all: $(BUILD)/kappa-simavr

# plant_link.c: full-peripheral runs (the plant on the host, through the pins); mpu6050.c: the
# gyro on the TWI bus; twi_fix.c: simavr 1.6's TWI master made to behave like the chip's
SOURCES = $(HERE)harness.c $(HERE)plant_link.c $(HERE)mpu6050.c $(HERE)twi_fix.c
$(BUILD)/kappa-simavr: $(SOURCES) $(wildcard $(HERE)*.h) $(HERE)Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -I$(SIMAVR_INC) $(SOURCES) -lsimavr -lutil -lm -o $@

clean:
	rm -rf $(BUILD)
