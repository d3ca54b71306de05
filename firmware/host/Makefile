# The CAN firmware built for the host (gcc, -Werror): a shared library that host/can_sim.py
# loads with ctypes and bridges to a python-can bus. Portable firmware files only; the hal_*.c
# files (AVR registers) are replaced by hal_host.c, the MCP2515 by mcp2515_model.c.
#   make -C firmware/host [BUILD=dir] [GENERATED=dir] [CAN_NODE=1] [CAN_OSC=16000000]
HERE      := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
SRC       := $(abspath $(HERE)../src)
GENERATED ?= $(abspath $(HERE)../generated)
BUILD     ?= $(abspath $(HERE)../../build/can-host)
CAN_NODE    ?= 1
CAN_OSC     ?= 16000000
CAN_BITRATE ?= 500000
HOST_CC ?= gcc
CFLAGS := -std=gnu99 -O1 -g -fPIC -Wall -Wextra -Wshadow -Werror -ffp-contract=off \
          -DKAPPA_CAN=1 -DKAPPA_CAN_NODE=$(CAN_NODE) -DKAPPA_CAN_OSC_HZ=$(CAN_OSC)UL \
          -DKAPPA_CAN_BITRATE=$(CAN_BITRATE)UL -I$(HERE) -I$(SRC) -I$(GENERATED)
FIRMWARE := app.c can_link.c cobs.c control.c encoder.c frame.c gyro.c mcp2515.c motor.c params.c \
            reference.c
SRCS := $(addprefix $(SRC)/,$(FIRMWARE)) $(GENERATED)/kappa_controller.c \
        $(HERE)hal_host.c $(HERE)mcp2515_model.c $(HERE)can_host.c
LIB  := $(BUILD)/libkappa_can.so

.PHONY: all clean
all: $(LIB)

$(LIB): $(SRCS) $(wildcard $(SRC)/*.h) $(wildcard $(GENERATED)/*.h) $(wildcard $(HERE)*.h) $(HERE)Makefile
	@mkdir -p $(BUILD)
	$(HOST_CC) $(CFLAGS) -shared -Wl,-z,defs $(SRCS) -lm -o $@.tmp
	mv -f $@.tmp $@

clean:
	rm -rf $(BUILD)
