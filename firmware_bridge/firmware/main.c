/* main.c - flatuav arm MCU firmware (ATmega328P, 16 MHz): three servos at 50 Hz driven over the
 * serial protocol of firmware_bridge/PROTOCOL.md, with a link watchdog (safe pose after 250 ms
 * without a valid frame) and the AVR hardware watchdog (reset if the main loop stalls 120 ms). */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/wdt.h>
#include "link.h"
#include "servo_pwm.h"

/* MCUSR must be read and cleared, and the watchdog stopped, before anything else runs:
 * after a watchdog reset it stays enabled with the shortest timeout. */
static uint8_t mcusr_at_boot __attribute__((section(".noinit")));
void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void)
{
	mcusr_at_boot = MCUSR;
	MCUSR = 0;
	wdt_disable();
}

int main(void)
{
	pwm_init(link_boot_pose());
	link_init(mcusr_at_boot);
	wdt_enable(WDTO_120MS);
	sei();
	for (;;) {
		wdt_reset();
		link_poll();
		link_watchdog();
	}
}
