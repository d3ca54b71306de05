# kappa firmware for the Arduino UNO (ATmega328P at 16 MHz), bare metal avr-libc C99.
#
#   make                         -> $(BUILD)/kappa.elf, kappa.hex, size report
#   make GENERATED=dir BUILD=dir -> with generated controller code from another directory
#   make BAUD=1000000            -> 1 Mbaud UART (default 115200)
#   make size                    -> flash and static RAM use (avr-size)
#   make NUMERIC=fixed           -> the fixed-point controller (GENERATED must hold
#                                   kappa_controller_fixed.{c,h}: kappa generate --numeric fixed),
#                                   into build/firmware-fixed
#   make CAN=1 [CAN_NODE=1] [CAN_OSC=16000000] [CAN_BITRATE=500000]
#                                -> the protocol over CAN (MCP2515 on SPI) instead of the UART,
#                                   into build/firmware-can (PROTOCOL_CAN.md)
#
# Used by `kappa build`, the tests and CI. Needs gcc-avr, avr-libc, binutils-avr.
HERE      := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
ROOT      := $(abspath $(HERE)..)
CAN       ?= 0
NUMERIC   ?= float
BUILD     ?= $(ROOT)/build/firmware$(if $(filter fixed,$(NUMERIC)),-fixed)$(if $(filter 1,$(CAN)),-can)
GENERATED ?= $(HERE)generated
BAUD      ?= 115200
MCU       := atmega328p
F_CPU     := 16000000UL

# CAN transport (off by default: the default build does not reference the CAN files)
CAN_NODE    ?= 1
CAN_OSC     ?= 16000000
CAN_BITRATE ?= 500000
ifeq ($(CAN),1)
CAN_CFLAGS := -DKAPPA_CAN=1 -DKAPPA_CAN_NODE=$(CAN_NODE) -DKAPPA_CAN_OSC_HZ=$(CAN_OSC)UL \
              -DKAPPA_CAN_BITRATE=$(CAN_BITRATE)UL
endif

# float: kappa_controller.c; fixed: kappa_controller_fixed.c (firmware/src/controller.h picks the header)
ifeq ($(NUMERIC),fixed)
CONTROLLER := kappa_controller_fixed
NUMERIC_CFLAGS := -DKAPPA_USE_FIXED=1
else ifeq ($(NUMERIC),float)
CONTROLLER := kappa_controller
else
$(error NUMERIC must be float or fixed, not $(NUMERIC))
endif

CC      := avr-gcc
OBJCOPY := avr-objcopy
SIZE    := avr-size
# The generated controller is compiled as is (plain -Os, no LTO): its cycles per step are then
# the ones `kappa bench` measures. The firmware's own files use LTO, which keeps the image
# under 16 KB of the UNO's 32 KB flash.
CFLAGS  := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DKAPPA_BAUD=$(BAUD)UL -Os -std=gnu99 \
           -Wall -Wextra -Wshadow -ffunction-sections -fdata-sections \
           -I$(HERE)src -I$(GENERATED) $(NUMERIC_CFLAGS) $(CAN_CFLAGS) $(EXTRA_CFLAGS)
LTO     := -flto
# -mrelax: the linker turns CALL/JMP into RCALL/RJMP where the target is near, one cycle per
# call in the soft-float library (about 85 cycles of the float step)
LDFLAGS := -mmcu=$(MCU) -Os $(LTO) -mrelax -Wl,--gc-sections -Wl,-Map=$(BUILD)/kappa.map $(EXTRA_CFLAGS)
LDLIBS  := -lm

SRCS := $(sort $(wildcard $(HERE)src/*.c))
OBJS := $(patsubst $(HERE)src/%.c,$(BUILD)/obj/%.o,$(SRCS)) $(BUILD)/obj/$(CONTROLLER).o

.PHONY: all size clean
all: $(BUILD)/kappa.hex size

$(BUILD)/obj/%.o: $(HERE)src/%.c $(HERE)Makefile
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(LTO) -MMD -MP -c $< -o $@

$(BUILD)/obj/$(CONTROLLER).o: $(GENERATED)/$(CONTROLLER).c $(HERE)Makefile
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
