# Cycle benchmark and on-target check of the generated fixed-point step (see bench_fixed.c).
#   make -C firmware/bench_fixed BUILD=dir GEN=dir DATA=dir dir/bench_fixed.elf
# GEN: kappa_controller_fixed.{c,h} + kappa_config.h; DATA: bench_fixed_data.h (recorded inputs
# and check cases). codegen/fixed/avr_bench.py writes both and runs the ELF in simavr.
HERE   := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD  ?= $(HERE)build
GEN    ?= $(HERE)../generated
DATA   ?= $(BUILD)
CC     := avr-gcc
MCU    ?= atmega328p
OPT    ?= -Os
CFLAGS := -mmcu=$(MCU) $(OPT) -std=gnu99 -DF_CPU=16000000UL -Wall -Wextra -Werror \
          -ffunction-sections -fdata-sections
LDFLAGS := -Wl,--gc-sections -mrelax   # as firmware/Makefile
LDLIBS  := -lm

.PHONY: all clean
all: $(BUILD)/bench_fixed.elf

$(BUILD)/bench_fixed.elf: $(HERE)bench_fixed.c $(GEN)/kappa_controller_fixed.c $(GEN)/kappa_controller_fixed.h $(GEN)/kappa_config.h $(DATA)/bench_fixed_data.h $(HERE)Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -I$(GEN) -I$(DATA) $(HERE)bench_fixed.c $(GEN)/kappa_controller_fixed.c $(LDFLAGS) $(LDLIBS) -o $@

# the same step on cases the harness streams (bench_fixed_stream.c; DATA: bench_fixed_stream.h)
$(BUILD)/bench_fixed_stream.elf: $(HERE)bench_fixed_stream.c $(GEN)/kappa_controller_fixed.c $(GEN)/kappa_controller_fixed.h $(GEN)/kappa_config.h $(DATA)/bench_fixed_stream.h $(HERE)Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -I$(GEN) -I$(DATA) $(HERE)bench_fixed_stream.c $(GEN)/kappa_controller_fixed.c $(LDFLAGS) $(LDLIBS) -o $@

clean:
	rm -rf $(BUILD)
