# Cycle-benchmark firmware for the emulated ATmega328P (see bench.h).
#   make -C firmware/bench BUILD=dir GEN=dir DATA=dir [CASADI=dir] dir/bench_kappa.elf dir/bench_casadi.elf
# GEN: generated kappa_controller.{c,h} + kappa_config.h; DATA: bench_inputs.h;
# CASADI: kappa_casadi.{c,h} from casadi's CodeGenerator; CASADI_COMPOSED=1: the step takes the
# tunables (derived constants inside it), 0: it takes the derived constants (see bench_casadi.c).
# BENCH_STREAM=1: the cases come from the harness's --input file (see bench.h).
# host/bench_avr.py writes GEN, DATA and CASADI.
HERE   := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD  ?= $(HERE)build
GEN    ?= $(HERE)../generated
DATA   ?= $(BUILD)
CASADI ?= $(BUILD)
CASADI_COMPOSED ?= 1
BENCH_STREAM ?= 0
CC     := avr-gcc
MCU    ?= atmega328p
OPT    ?= -Os
CFLAGS := -mmcu=$(MCU) $(OPT) -std=gnu99 -DF_CPU=16000000UL -Wall -Wextra \
          -ffunction-sections -fdata-sections -DBENCH_STREAM=$(BENCH_STREAM)
LDFLAGS := -Wl,--gc-sections -mrelax   # as firmware/Makefile (both implementations)
LDLIBS  := -lm
COMMON  := $(HERE)bench_main.c $(HERE)bench.h $(DATA)/bench_inputs.h $(HERE)Makefile

.PHONY: all clean
all: $(BUILD)/bench_kappa.elf

$(BUILD)/bench_kappa.elf: $(HERE)bench_kappa.c $(GEN)/kappa_controller.c $(GEN)/kappa_controller.h $(GEN)/kappa_config.h $(COMMON)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -I$(HERE) -I$(GEN) -I$(DATA) $(HERE)bench_main.c $(HERE)bench_kappa.c $(GEN)/kappa_controller.c $(LDFLAGS) $(LDLIBS) -o $@

$(BUILD)/bench_casadi.elf: $(HERE)bench_casadi.c $(CASADI)/kappa_casadi.c $(CASADI)/kappa_casadi.h $(COMMON)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -DBENCH_CASADI_COMPOSED=$(CASADI_COMPOSED) -Wno-unused-parameter -I$(HERE) -I$(CASADI) -I$(DATA) $(HERE)bench_main.c $(HERE)bench_casadi.c $(CASADI)/kappa_casadi.c $(LDFLAGS) $(LDLIBS) -o $@

clean:
	rm -rf $(BUILD)
