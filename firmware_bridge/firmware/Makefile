# flatuav arm MCU firmware: `make -C firmware_bridge/firmware` -> build/flatuav_servo.{elf,hex}
# BUILD=<dir> puts the outputs elsewhere (the tests build into a temporary directory).
# EXTRA_CFLAGS=-DFUAV_TEST_HOOKS builds the test variant (a message that hangs the main loop, used
# to check the AVR hardware watchdog in simavr); never flash that one.
MCU    ?= atmega328p
F_CPU  ?= 16000000UL
BAUD   ?= 115200UL
BUILD  ?= build
CC      = avr-gcc
OBJCOPY = avr-objcopy
SIZE    = avr-size
CFLAGS  = -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DBAUD=$(BAUD) -Os -std=gnu11 -Wall -Wextra -Werror \
          -ffunction-sections -fdata-sections $(EXTRA_CFLAGS)
LDFLAGS = -mmcu=$(MCU) -Wl,--gc-sections
SRCS    = main.c link.c servo_pwm.c
HDRS    = link.h servo_pwm.h protocol_gen.h
OBJS    = $(SRCS:%.c=$(BUILD)/%.o)

.PHONY: all clean size

all: $(BUILD)/flatuav_servo.elf $(BUILD)/flatuav_servo.hex

$(BUILD)/%.o: %.c $(HDRS) Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -c $< -o $@

$(BUILD)/flatuav_servo.elf: $(OBJS)
	$(CC) $(LDFLAGS) $(OBJS) -o $@
	$(SIZE) $@

$(BUILD)/flatuav_servo.hex: $(BUILD)/flatuav_servo.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

size: $(BUILD)/flatuav_servo.elf
	$(SIZE) -C --mcu=$(MCU) $<

clean:
	rm -rf $(BUILD)
