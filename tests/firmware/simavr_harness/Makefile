# simavr harness for the firmware-in-the-loop tests (tests/firmware/test_firmware_sim.py).
# BUILD=<dir> puts the binary elsewhere (the tests use a temporary directory).
BUILD  ?= build
CFLAGS  = -O2 -Wall -Wextra -Werror $(shell pkg-config --cflags simavr simavrparts)
LDLIBS  = $(shell pkg-config --libs simavr simavrparts) -lelf -lpthread -lutil

$(BUILD)/fuav_harness: harness.c Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $< -o $@ $(LDLIBS)

clean:
	rm -rf $(BUILD)
