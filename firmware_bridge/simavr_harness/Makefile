# simavr harness: runs the firmware ELF in simavr behind a pty (firmware_bridge/mcu_sim.py builds it
# into ~/.cache/flatuav/mcu-sim/; used by `flatuav servo --simulate`, `flatuav demo` and the tests).
# BUILD=<dir> puts the binary elsewhere (mcu_sim always passes its cache directory).
BUILD  ?= build
CFLAGS  = -O2 -Wall -Wextra -Werror $(shell pkg-config --cflags simavr simavrparts)
LDLIBS  = $(shell pkg-config --libs simavr simavrparts) -lelf -lpthread -lutil

$(BUILD)/fuav_harness: harness.c Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $< -o $@ $(LDLIBS)

clean:
	rm -rf $(BUILD)
