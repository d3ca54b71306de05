# Builds the kappa simavr harness: $(BUILD)/kappa-simavr
# Needs: gcc, libsimavr-dev (apt-get install -y gcc-avr avr-libc binutils-avr simavr libsimavr-dev)
HERE  := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD ?= $(HERE)build
CC    = gcc
CFLAGS ?= -O2 -std=gnu99 -Wall -Wextra -Wno-unused-parameter -Wno-missing-field-initializers
SIMAVR_INC ?= /usr/include/simavr

.PHONY: all inproc clean
all: $(BUILD)/kappa-simavr
inproc: $(BUILD)/libkappa-simavr.so

# plant_link.c: full-peripheral runs (the plant on the host, through the pins); mpu6050.c: the
# gyro on the TWI bus; twi_fix.c: simavr 1.6's TWI master made to behave like the chip's
SOURCES = $(HERE)harness.c $(HERE)plant_link.c $(HERE)mpu6050.c $(HERE)twi_fix.c
$(BUILD)/kappa-simavr: $(SOURCES) $(wildcard $(HERE)*.h) $(HERE)Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -I$(SIMAVR_INC) $(SOURCES) -lsimavr -lutil -lm -o $@

# inproc.c: the same core inside the host process (kappa.host.transport_inproc, ctypes): the fast PIL.
#   make -C firmware/emulator inproc   -> $(BUILD)/libkappa-simavr.so (links libsimavr.so)
LIB_SOURCES = $(HERE)inproc.c $(HERE)twi_fix.c
$(BUILD)/libkappa-simavr.so: $(LIB_SOURCES) $(HERE)twi_fix.h $(HERE)Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -fPIC -shared -I$(SIMAVR_INC) $(LIB_SOURCES) -lsimavr -lm -o $@.tmp
	mv -f $@.tmp $@

clean:
	rm -rf $(BUILD)

# The UNO's bootloader, for the harness's --bootloader (flashing the emulated board with avrdude):
# optiboot from Debian's arduino-core-avr (its source, beside the HEX it ships), built with that
# package's own flags for the atmega328 target less the LED flashes at start. Built so, its
# optiboot_atmega328.hex is 532 bytes with Debian's avr-gcc 5.4: 20 of them past the end of the
# flash and the version word at 0x7FFE over watchdogConfig's WDCE write, so it never starts the
# application. Without the flashes the same source is 496 bytes and fits below the version word.
#   make -C firmware/emulator bootloader   -> $(BUILD)/optiboot_atmega328.hex
OPTIBOOT_SRC ?= /usr/share/arduino/hardware/arduino/avr/bootloaders/optiboot
OPTIBOOT_CFLAGS = -Os -fno-inline-small-functions -fno-split-wide-types -mshort-calls -mmcu=atmega328p \
                  -DF_CPU=16000000L -DBAUD_RATE=115200 -DLED_START_FLASHES=0 -Wall -Wno-unused-function
OPTIBOOT_LDFLAGS = -Wl,--section-start=.text=0x7e00 -Wl,--section-start=.version=0x7ffe -Wl,--relax \
                   -Wl,--gc-sections -nostartfiles -nostdlib
OPTIBOOT_MAX_TEXT = 510   # 0x7E00 up to the version word at 0x7FFE

.PHONY: bootloader
bootloader: $(BUILD)/optiboot_atmega328.hex

$(BUILD)/optiboot_atmega328.elf: $(OPTIBOOT_SRC)/optiboot.c $(HERE)Makefile
	@mkdir -p $(BUILD)
	avr-gcc $(OPTIBOOT_CFLAGS) $(OPTIBOOT_LDFLAGS) $< -o $@.tmp
	@size=$$(avr-size -A $@.tmp | awk '$$1 == ".text" { print $$2 }'); \
	 if [ "$$size" -gt $(OPTIBOOT_MAX_TEXT) ]; then \
	   echo "optiboot: $$size bytes of code, the boot section holds $(OPTIBOOT_MAX_TEXT)" >&2; rm -f $@.tmp; exit 1; fi
	mv -f $@.tmp $@

$(BUILD)/optiboot_atmega328.hex: $(BUILD)/optiboot_atmega328.elf
	avr-objcopy -j .text -j .data -j .version --set-section-flags .version=alloc,load -O ihex $< $@.tmp
	mv -f $@.tmp $@
