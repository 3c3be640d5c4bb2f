/* servo_pwm.c - Timer1 hardware PWM (channels 0, 1), software-timed gripper (channel 2),
 * schedule ring buffer played one frame per 20 ms period.
 *
 * Timeline of period n (Timer1 counts 0..39999):
 *   t = 0       TIMER1_OVF: output the frame latched in period n-1 (OC1A/B run on their own,
 *               the gripper pulse is started here), decide the frame of period n+1, arm Timer0;
 *   t = 2.6 ms  TIMER0_COMPA: every pulse of period n has ended (they are <= 2.5 ms), latch the
 *               frame of period n+1 and write it to OCR1A/B.
 * On hardware OCR1A/B are double buffered and take the written value at the next BOTTOM; simavr
 * 1.6 applies OCR writes at once, but as the compare of period n has already passed there the
 * value first acts in period n+1 too. So all three channels change in the same period on both,
 * and no write can cut a pulse short (writing OCR1x in mid-pulse gives runt pulses in simavr).
 * The gripper pulse rises in that interrupt at Timer1 count 32 (16 us after OC1A/B; the count is
 * read again right after the rise), Timer2 (prescaler 256) wakes the CPU about 80 us before the end
 * and the TIMER2_COMPA interrupt busy-waits on TCNT1 for the exact falling edge, so its width is
 * exact to about one 0.5 us tick. */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <util/atomic.h>
#include "servo_pwm.h"

#define SLOTS FUAV_SCHED_CAPACITY
#define SLOT_MASK (SLOTS - 1)
#if (SLOTS & SLOT_MASK) != 0
#error "FUAV_SCHED_CAPACITY must be a power of two"
#endif
#define TOP_TICKS ((uint16_t)(FUAV_PERIOD_US * 2u - 1u))
#define GRIP_WAKE_MARGIN_US 80u
#define GRIP_RISE_TICKS 32u /* the gripper pulse starts 16 us into the period */
#define LATCH_TIMER0_TICKS 163u /* 163 x 16 us = 2.608 ms: after the longest pulse (2.5 ms) */

static uint16_t slot_pulses[SLOTS][FUAV_N_CHANNELS];
static uint32_t slot_frame[SLOTS];
static volatile uint8_t slot_valid[SLOTS];

static volatile uint16_t out_us[FUAV_N_CHANNELS];   /* being output this period */
static volatile uint16_t latched_us[FUAV_N_CHANNELS]; /* committed for the next period */
static volatile uint16_t next_us[FUAV_N_CHANNELS];  /* decided for the next period, latched at 2.6 ms */
static volatile uint16_t hold_us[FUAV_N_CHANNELS];  /* manual / safe target */
static volatile uint8_t playing, safe_active, sched_done;
static volatile uint32_t play_index, n_frames;
static volatile uint16_t underruns;
static volatile uint32_t periods;
static volatile uint16_t grip_end_ticks;

uint16_t pwm_clamp_us(uint16_t us)
{
	if (us < FUAV_PULSE_MIN_US)
		return FUAV_PULSE_MIN_US;
	if (us > FUAV_PULSE_MAX_US)
		return FUAV_PULSE_MAX_US;
	return us;
}

void pwm_init(const uint16_t *initial_us)
{
	for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++) {
		uint16_t us = pwm_clamp_us(initial_us[c]);
		out_us[c] = latched_us[c] = next_us[c] = hold_us[c] = us;
	}
	safe_active = 1;
	DDRB |= _BV(PB1) | _BV(PB2);
	DDRD |= _BV(PD7) | _BV(PD4);
	PORTD |= _BV(PD4);
	/* Timer2: stopped; its compare A interrupt ends the gripper pulse. Timer0: stopped; its
	 * compare A interrupt latches the next frame 2.6 ms into each period. */
	TCCR2A = 0;
	TCCR2B = 0;
	TCCR0A = 0;
	TCCR0B = 0;
	/* Timer1 mode 14: WGM13:0 = 1110, TOP = ICR1; non-inverting on OC1A/OC1B; prescaler 8. */
	TCCR1A = _BV(COM1A1) | _BV(COM1B1) | _BV(WGM11);
	ICR1 = TOP_TICKS;
	OCR1A = out_us[0] * 2u - 1u;
	OCR1B = out_us[1] * 2u - 1u;
	TCNT1 = 0;
	TIMSK1 = _BV(TOIE1);
	TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS11);
}

static void next_from_hold(void)
{
	for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
		next_us[c] = hold_us[c];
}

ISR(TIMER1_OVF_vect)
{
	/* 1. start this period's pulses from next_us (decided in the previous period). The gripper
	 * rises at a fixed Timer1 count so its period does not jitter with the interrupt latency
	 * (main-loop atomic blocks delay this interrupt by up to a few us). */
	while (TCNT1 < GRIP_RISE_TICKS)
		;
	PORTD |= _BV(PD7);
	uint16_t rise = TCNT1;
	uint16_t g = latched_us[2];
	grip_end_ticks = rise + g * 2u - 1u; /* -1: the busy-wait loop and the TCNT1 read after the rise each lag by part of a tick */
	TCNT2 = 0;
	OCR2A = (uint8_t)((g - GRIP_WAKE_MARGIN_US) / 16u);
	TIFR2 = _BV(OCF2A);
	TIMSK2 = _BV(OCIE2A);
	TCCR2B = _BV(CS22) | _BV(CS21); /* clk/256: 16 us */
	TCNT0 = 0;
	OCR0A = LATCH_TIMER0_TICKS;
	TIFR0 = _BV(OCF0A);
	TIMSK0 = _BV(OCIE0A);
	TCCR0B = _BV(CS02); /* clk/256: 16 us */
	for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
		out_us[c] = latched_us[c];
	periods++;

	/* 2. decide the next period */
	if (safe_active || !playing) {
		next_from_hold();
		return;
	}
	uint32_t idx = play_index;
	uint8_t s = (uint8_t)(idx & SLOT_MASK);
	if (slot_valid[s] && slot_frame[s] == idx) {
		for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
			next_us[c] = slot_pulses[s][c];
		slot_valid[s] = 0;
	} else if (underruns != 0xFFFF) {
		underruns++; /* no data in time: hold the previous pulses */
	}
	play_index = idx + 1;
	if (play_index >= n_frames) {
		playing = 0;
		sched_done = 1;
		for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
			hold_us[c] = next_us[c];
	}
}

ISR(TIMER0_COMPA_vect)
{
	TCCR0B = 0;
	TIMSK0 = 0;
	for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
		latched_us[c] = next_us[c];
	OCR1A = latched_us[0] * 2u - 1u; /* fast PWM: high for OCR1x + 1 ticks */
	OCR1B = latched_us[1] * 2u - 1u;
}

ISR(TIMER2_COMPA_vect)
{
	TCCR2B = 0;
	TIMSK2 = 0;
	uint16_t end = grip_end_ticks;
	while ((int16_t)(TCNT1 - end) < 0)
		;
	PORTD &= ~_BV(PD7);
}

void pwm_set_manual(const uint16_t *pulses_us)
{
	ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
		for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
			hold_us[c] = pwm_clamp_us(pulses_us[c]);
		playing = 0;
		safe_active = 0;
		next_from_hold();
	}
	PORTD &= ~_BV(PD4);
}

void pwm_enter_safe(const uint16_t *safe_us)
{
	ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
		for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
			hold_us[c] = pwm_clamp_us(safe_us[c]);
		playing = 0;
		safe_active = 1;
		next_from_hold();
	}
	PORTD |= _BV(PD4);
}

uint8_t pwm_in_safe_pose(void)
{
	return safe_active;
}

uint8_t pwm_sched_store(uint32_t frame, const uint16_t *pulses_us)
{
	uint8_t err = 0;
	ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
		uint32_t base = (playing || sched_done) ? play_index : 0;
		if (frame < base) {
			err = FUAV_ERR_LATE;
		} else if (frame - base >= SLOTS) {
			err = FUAV_ERR_FULL;
		} else {
			uint8_t s = (uint8_t)(frame & SLOT_MASK);
			for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
				slot_pulses[s][c] = pwm_clamp_us(pulses_us[c]);
			slot_frame[s] = frame;
			slot_valid[s] = 1;
		}
	}
	return err;
}

void pwm_sched_start(uint32_t frames)
{
	ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
		/* slots stored before START were for frames 0.. of this schedule */
		play_index = 0;
		n_frames = frames;
		underruns = 0;
		sched_done = 0;
		safe_active = 0;
		playing = frames > 0;
		for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
			hold_us[c] = next_us[c];
	}
	PORTD &= ~_BV(PD4);
}

void pwm_sched_stop(void)
{
	ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
		playing = 0;
		sched_done = 0; /* a new schedule counts its frames from 0 again */
		play_index = 0;
		n_frames = 0;
		for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
			hold_us[c] = next_us[c];
		for (uint8_t s = 0; s < SLOTS; s++)
			slot_valid[s] = 0;
	}
}

uint8_t pwm_sched_free_slots(void)
{
	uint8_t used = 0;
	for (uint8_t s = 0; s < SLOTS; s++)
		used += slot_valid[s] ? 1 : 0;
	return (uint8_t)(SLOTS - used);
}

uint32_t pwm_play_index(void)
{
	uint32_t v;
	ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { v = (playing || sched_done) ? play_index : 0; }
	return v;
}

void pwm_get_status(pwm_status_t *st)
{
	ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
		for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
			st->pulses_us[c] = out_us[c];
		st->flags = (playing ? FUAV_FLAG_PLAYING : 0) | (safe_active ? FUAV_FLAG_SAFE_POSE : 0)
			| (sched_done ? FUAV_FLAG_SCHED_DONE : 0);
		st->play_index = play_index;
		st->n_frames = n_frames;
		st->underruns = underruns;
		st->periods = periods;
	}
	st->buffered = (uint8_t)(SLOTS - pwm_sched_free_slots());
}

uint32_t pwm_micros(void)
{
	uint32_t p;
	uint16_t t;
	ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
		p = periods;
		t = TCNT1;
		if ((TIFR1 & _BV(TOV1)) && t < TOP_TICKS / 2)
			p++; /* overflow happened but its interrupt has not run yet */
	}
	return p * FUAV_PERIOD_US + t / 2u;
}
