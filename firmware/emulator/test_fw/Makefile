# Test firmwares for the simavr harness: $(BUILD)/<name>.elf
HERE   := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD  ?= $(HERE)build
CC     := avr-gcc
CFLAGS := -mmcu=atmega328p -Os -std=gnu99 -DF_CPU=16000000UL -Wall -Wextra
NAMES  := markers uart_echo watchdog encoder crash

.PHONY: all clean
all: $(NAMES:%=$(BUILD)/%.elf)

$(BUILD)/%.elf: $(HERE)%.c $(HERE)Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $< -o $@

clean:
	rm -rf $(BUILD)
