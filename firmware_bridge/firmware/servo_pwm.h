/* servo_pwm.h - three servo channels at 50 Hz on the ATmega328P (16 MHz).
 *
 * Channel 0 (arm tilt): OC1A = PB1 (Arduino D9), Timer1 hardware fast PWM.
 * Channel 1 (arm yaw):  OC1B = PB2 (Arduino D10), Timer1 hardware fast PWM.
 * Channel 2 (gripper):  PD7 (Arduino D7), timed in software from Timer1's count (see servo_pwm.c).
 * PD4 (Arduino D4) is high while the safe pose is held (boot, link watchdog); wire an LED to it.
 * Nothing else on port B is driven from software: in simavr 1.6 a PORTB write re-drives every
 * port-B pin from the PORTB register and so hides the OC1A/OC1B levels from pin observers.
 * Timer1: mode 14 (fast PWM, TOP = ICR1 = 39999), prescaler 8: 0.5 us ticks, 20.000 ms period. */
#ifndef FUAV_SERVO_PWM_H
#define FUAV_SERVO_PWM_H

#include <stdint.h>
#include "protocol_gen.h"

void pwm_init(const uint16_t *initial_us);
/* Hold these pulses (us, clamped to [500, 2500]) from the next period on; stops a schedule. */
void pwm_set_manual(const uint16_t *pulses_us);
/* Move to and hold the safe pose (link watchdog), stopping a schedule. */
void pwm_enter_safe(const uint16_t *safe_us);
uint8_t pwm_in_safe_pose(void);
/* Schedule ring: store one frame; returns 0 or a FUAV_ERR_* code (LATE, FULL). */
uint8_t pwm_sched_store(uint32_t frame, const uint16_t *pulses_us);
void pwm_sched_start(uint32_t n_frames);
void pwm_sched_stop(void);
uint8_t pwm_sched_free_slots(void);
uint32_t pwm_play_index(void);

typedef struct {
	uint16_t pulses_us[FUAV_N_CHANNELS];
	uint8_t flags;
	uint32_t play_index, n_frames;
	uint8_t buffered;
	uint16_t underruns;
	uint32_t periods;
} pwm_status_t;
void pwm_get_status(pwm_status_t *st);
/* Microseconds since pwm_init (PWM periods x 20000 + the current period's part; wraps after
 * 71 minutes, so only differences are meaningful). */
uint32_t pwm_micros(void);
uint16_t pwm_clamp_us(uint16_t us);

#endif
