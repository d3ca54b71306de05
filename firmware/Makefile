# kappa firmware for the Arduino UNO (ATmega328P at 16 MHz), bare metal avr-libc C99.
#
#   make                         -> $(BUILD)/kappa.elf, kappa.hex, size report
#   make GENERATED=dir BUILD=dir -> with generated controller code from another directory
#   make BAUD=1000000            -> 1 Mbaud UART (default 115200)
#   make size                    -> flash and static RAM use (avr-size)
#
# Used by `kappa build`, the tests and CI. Needs gcc-avr, avr-libc, binutils-avr.
HERE      := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
ROOT      := $(abspath $(HERE)..)
BUILD     ?= $(ROOT)/build/firmware
GENERATED ?= $(HERE)generated
BAUD      ?= 115200
MCU       := atmega328p
F_CPU     := 16000000UL

CC      := avr-gcc
OBJCOPY := avr-objcopy
SIZE    := avr-size
# The generated controller is compiled as is (plain -Os, no LTO): its cycles per step are then
# the ones `kappa bench` measures. The firmware's own files use LTO, which keeps the image
# under 16 KB of the UNO's 32 KB flash.
CFLAGS  := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DKAPPA_BAUD=$(BAUD)UL -Os -std=gnu99 \
           -Wall -Wextra -Wshadow -ffunction-sections -fdata-sections \
           -I$(HERE)src -I$(GENERATED) $(EXTRA_CFLAGS)
LTO     := -flto
LDFLAGS := -mmcu=$(MCU) -Os $(LTO) -Wl,--gc-sections -Wl,-Map=$(BUILD)/kappa.map $(EXTRA_CFLAGS)
LDLIBS  := -lm

SRCS := $(sort $(wildcard $(HERE)src/*.c))
OBJS := $(patsubst $(HERE)src/%.c,$(BUILD)/obj/%.o,$(SRCS)) $(BUILD)/obj/kappa_controller.o

.PHONY: all size clean
all: $(BUILD)/kappa.hex size

$(BUILD)/obj/%.o: $(HERE)src/%.c $(HERE)Makefile
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(LTO) -MMD -MP -c $< -o $@

$(BUILD)/obj/kappa_controller.o: $(GENERATED)/kappa_controller.c $(HERE)Makefile
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -MMD -MP -c $< -o $@

# linked under a temporary name and renamed: an emulator reading the old ELF is never torn
$(BUILD)/kappa.elf: $(OBJS)
	$(CC) $(LDFLAGS) $^ $(LDLIBS) -o $@.tmp
	mv -f $@.tmp $@

$(BUILD)/kappa.hex: $(BUILD)/kappa.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@.tmp
	mv -f $@.tmp $@

size: $(BUILD)/kappa.elf
	$(SIZE) -A $<

clean:
	rm -rf $(BUILD)

-include $(OBJS:.o=.d)
