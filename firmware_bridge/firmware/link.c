/* link.c - the serial protocol of firmware_bridge/PROTOCOL.md on the ATmega328P's USART0.
 *
 * Receive: USART_RX interrupt -> 128-byte ring (the hardware has a 2-byte FIFO; simavr's
 * 64-byte buffer would hide overruns, so the ring is drained in the main loop and its overflow
 * counted as dropped frames). A frame is the bytes up to a 0x00 delimiter; it is COBS-decoded,
 * its CRC, version, type and payload length checked, then acted on. Every request is answered
 * (ACK, VERSION, STATUS or NAK with the request's sequence number); a refused request changes
 * nothing. Transmit is blocking (replies are at most 37 bytes on the wire); NAKs of corrupt frames
 * are rate limited (see dropped()). */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <util/atomic.h>
#include <util/crc16.h>
#include <string.h>
#include "link.h"
#include "protocol_gen.h"
#include "servo_pwm.h"

#ifndef BAUD
#define BAUD 115200UL
#endif
#define RX_RING 128u
#define RX_MASK (RX_RING - 1u)
#define RX_BUDGET 32u

static volatile uint8_t rx_ring[RX_RING];
static volatile uint8_t rx_head, rx_tail;
static volatile uint8_t rx_overrun;

static uint8_t enc[FUAV_MAX_ENCODED + 2];
static uint8_t enc_len;
static uint8_t enc_overflow;
static uint8_t frame[FUAV_MAX_FRAME + 1];

static uint8_t reset_flags_at_boot;
static uint8_t tx_seq_echo;
static uint8_t have_seq, expect_seq;
static uint8_t link_armed;
static uint32_t last_valid_us;
static uint16_t frames_ok, frames_dropped, seq_gaps, watchdog_trips;
static uint16_t safe_us[FUAV_N_CHANNELS];

/* The configured safe pose survives a reset without power loss (AVR watchdog, brown-out, reset
 * button): it is kept in .noinit RAM with a check word, so the MCU boots straight into it. */
static struct {
	uint16_t us[FUAV_N_CHANNELS];
	uint16_t check;
} kept_safe __attribute__((section(".noinit")));

static uint16_t kept_check(void)
{
	uint16_t crc = FUAV_CRC_INIT;
	const uint8_t *p = (const uint8_t *)kept_safe.us;
	for (uint8_t i = 0; i < sizeof kept_safe.us; i++)
		crc = _crc_xmodem_update(crc, p[i]);
	return crc ^ 0x5AFE;
}

const uint16_t *link_boot_pose(void)
{
	uint8_t ok = kept_safe.check == kept_check();
	for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++) {
		if (kept_safe.us[c] < FUAV_PULSE_MIN_US || kept_safe.us[c] > FUAV_PULSE_MAX_US)
			ok = 0;
	}
	for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
		safe_us[c] = ok ? kept_safe.us[c] : 1500;
	return safe_us;
}

ISR(USART_RX_vect)
{
	uint8_t status = UCSR0A;
	uint8_t b = UDR0;
	uint8_t next = (uint8_t)((rx_head + 1u) & RX_MASK);
	if ((status & (_BV(DOR0) | _BV(FE0))) || next == rx_tail) {
		rx_overrun = 1;
		return;
	}
	rx_ring[rx_head] = b;
	rx_head = next;
}

void link_init(uint8_t reset_flags)
{
	reset_flags_at_boot = reset_flags;
	/* simavr computes the baud rate when UBRR is written: set U2X first. */
	UCSR0A = _BV(U2X0);
	UBRR0H = (uint8_t)(((F_CPU / (8UL * BAUD)) - 1UL) >> 8);
	UBRR0L = (uint8_t)((F_CPU / (8UL * BAUD)) - 1UL);
	UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
	UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

static void uart_put(uint8_t b)
{
	while (!(UCSR0A & _BV(UDRE0)))
		;
	UDR0 = b;
}

/* COBS-encode and send header + payload + CRC. */
static void send_frame(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len)
{
	uint8_t body[FUAV_HEADER_SIZE + FUAV_MAX_PAYLOAD + FUAV_CRC_SIZE];
	uint8_t n = 0;
	body[n++] = FUAV_PROTOCOL_VERSION;
	body[n++] = type;
	body[n++] = seq;
	memcpy(&body[n], payload, len);
	n += len;
	uint16_t crc = FUAV_CRC_INIT;
	for (uint8_t i = 0; i < n; i++)
		crc = _crc_xmodem_update(crc, body[i]); /* poly 0x1021, MSB first */
	body[n++] = (uint8_t)(crc >> 8);
	body[n++] = (uint8_t)crc;
	/* COBS: frames are < 254 bytes, so one pass with a look-ahead per block */
	uint8_t start = 0;
	for (uint8_t i = 0; i <= n; i++) {
		if (i == n || body[i] == 0) {
			uart_put((uint8_t)(i - start + 1));
			for (uint8_t k = start; k < i; k++)
				uart_put(body[k]);
			start = (uint8_t)(i + 1);
		}
	}
	uart_put(0);
}

static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put_u32(uint8_t *p, uint32_t v)
{
	for (uint8_t i = 0; i < 4; i++)
		p[i] = (uint8_t)(v >> (8 * i));
}
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }
static uint32_t get_u32(const uint8_t *p)
{
	return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static void send_nak(uint8_t seq, uint8_t type, uint8_t err, uint32_t detail)
{
	uint8_t p[FUAV_LEN_NAK];
	p[FUAV_OFF_NAK_NAK_TYPE] = type;
	p[FUAV_OFF_NAK_ERROR] = err;
	put_u32(&p[FUAV_OFF_NAK_DETAIL], detail);
	send_frame(FUAV_MSG_NAK, seq, p, sizeof p);
}

static void send_ack(uint8_t seq, uint8_t type)
{
	uint8_t p[FUAV_LEN_ACK];
	p[FUAV_OFF_ACK_ACKED_TYPE] = type;
	p[FUAV_OFF_ACK_FREE_SLOTS] = pwm_sched_free_slots();
	send_frame(FUAV_MSG_ACK, seq, p, sizeof p);
}

/* A corrupt frame is counted and NAKed, but at most one such NAK per DROP_NAK_GAP_US: a NAK
 * (11 bytes on the wire) is longer than the shortest corrupt frame (2 bytes), so NAKing every one
 * of a stream of garbage would let the transmitter fall behind the receiver for good. */
#define DROP_NAK_GAP_US 2000UL
static uint32_t last_drop_nak_us;

static void dropped(uint8_t seq, uint8_t type, uint8_t err)
{
	if (frames_dropped != 0xFFFF)
		frames_dropped++;
	uint32_t now = pwm_micros();
	if (now - last_drop_nak_us >= DROP_NAK_GAP_US) {
		last_drop_nak_us = now;
		send_nak(seq, type, err, 0);
	}
}

static uint8_t pulses_in_range(const uint8_t *p, uint16_t *out)
{
	for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++) {
		out[c] = get_u16(&p[2 * c]);
		if (out[c] < FUAV_PULSE_MIN_US || out[c] > FUAV_PULSE_MAX_US)
			return 0;
	}
	return 1;
}

static uint8_t expected_len(uint8_t type, uint8_t len)
{
	switch (type) {
	case FUAV_MSG_HELLO: return len == FUAV_LEN_HELLO;
	case FUAV_MSG_SET_PULSES: return len == FUAV_LEN_SET_PULSES;
	case FUAV_MSG_SCHED_CHUNK:
		return len > FUAV_LEN_SCHED_CHUNK
			&& (len - FUAV_LEN_SCHED_CHUNK) % FUAV_ENTRY_SIZE_SCHED_CHUNK == 0
			&& (len - FUAV_LEN_SCHED_CHUNK) / FUAV_ENTRY_SIZE_SCHED_CHUNK <= FUAV_SCHED_CHUNK_MAX;
	case FUAV_MSG_SCHED_START: return len == FUAV_LEN_SCHED_START;
	case FUAV_MSG_SCHED_STOP: return len == FUAV_LEN_SCHED_STOP;
	case FUAV_MSG_HEARTBEAT: return len == FUAV_LEN_HEARTBEAT;
	case FUAV_MSG_GET_STATUS: return len == FUAV_LEN_GET_STATUS;
	case FUAV_MSG_SET_SAFE_POSE: return len == FUAV_LEN_SET_SAFE_POSE;
	default: return 0;
	}
}

static void handle(uint8_t type, uint8_t seq, const uint8_t *p, uint8_t len)
{
	uint16_t pulses[FUAV_N_CHANNELS];
	switch (type) {
	case FUAV_MSG_HELLO: {
		uint8_t v[FUAV_LEN_VERSION];
		v[FUAV_OFF_VERSION_PROTOCOL] = FUAV_PROTOCOL_VERSION;
		v[FUAV_OFF_VERSION_FW_MAJOR] = FUAV_FW_MAJOR;
		v[FUAV_OFF_VERSION_FW_MINOR] = FUAV_FW_MINOR;
		v[FUAV_OFF_VERSION_N_CHANNELS] = FUAV_N_CHANNELS;
		v[FUAV_OFF_VERSION_SCHED_CAPACITY] = FUAV_SCHED_CAPACITY;
		v[FUAV_OFF_VERSION_CHUNK_MAX] = FUAV_SCHED_CHUNK_MAX;
		v[FUAV_OFF_VERSION_RESET_FLAGS] = reset_flags_at_boot;
		send_frame(FUAV_MSG_VERSION, seq, v, sizeof v);
		return;
	}
	case FUAV_MSG_SET_PULSES:
	case FUAV_MSG_SET_SAFE_POSE:
		if (!pulses_in_range(p, pulses)) {
			send_nak(seq, type, FUAV_ERR_RANGE, 0);
			return;
		}
		if (type == FUAV_MSG_SET_PULSES) {
			pwm_set_manual(pulses);
		} else {
			memcpy(safe_us, pulses, sizeof safe_us);
			memcpy(kept_safe.us, pulses, sizeof kept_safe.us);
			kept_safe.check = kept_check();
			if (pwm_in_safe_pose())
				pwm_enter_safe(safe_us); /* already holding the safe pose: move to the new one */
		}
		send_ack(seq, type);
		return;
	case FUAV_MSG_SCHED_CHUNK: {
		uint32_t first = get_u32(&p[FUAV_OFF_SCHED_CHUNK_FIRST_FRAME]);
		uint8_t count = p[FUAV_OFF_SCHED_CHUNK_COUNT];
		const uint8_t *e = p + FUAV_LEN_SCHED_CHUNK;
		if (count == 0 || count != (len - FUAV_LEN_SCHED_CHUNK) / FUAV_ENTRY_SIZE_SCHED_CHUNK) {
			send_nak(seq, type, FUAV_ERR_LENGTH, 0);
			return;
		}
		for (uint8_t k = 0; k < count; k++) { /* check all before storing any */
			if (!pulses_in_range(e + k * FUAV_ENTRY_SIZE_SCHED_CHUNK, pulses)) {
				send_nak(seq, type, FUAV_ERR_RANGE, 0);
				return;
			}
		}
		uint32_t base = pwm_play_index();
		if (first < base) {
			send_nak(seq, type, FUAV_ERR_LATE, base);
			return;
		}
		if (first - base + count > FUAV_SCHED_CAPACITY) {
			send_nak(seq, type, FUAV_ERR_FULL, base);
			return;
		}
		for (uint8_t k = 0; k < count; k++) {
			pulses_in_range(e + k * FUAV_ENTRY_SIZE_SCHED_CHUNK, pulses);
			uint8_t err = pwm_sched_store(first + k, pulses);
			if (err) { /* the frame started playing meanwhile */
				send_nak(seq, type, err, pwm_play_index());
				return;
			}
		}
		send_ack(seq, type);
		return;
	}
	case FUAV_MSG_SCHED_START:
		pwm_sched_start(get_u32(&p[FUAV_OFF_SCHED_START_N_FRAMES]));
		send_ack(seq, type);
		return;
	case FUAV_MSG_SCHED_STOP:
		pwm_sched_stop();
		send_ack(seq, type);
		return;
	case FUAV_MSG_HEARTBEAT:
		send_ack(seq, type);
		return;
	case FUAV_MSG_GET_STATUS: {
		pwm_status_t st;
		uint8_t s[FUAV_LEN_STATUS];
		pwm_get_status(&st);
		for (uint8_t c = 0; c < FUAV_N_CHANNELS; c++)
			put_u16(&s[FUAV_OFF_STATUS_PULSES_US + 2 * c], st.pulses_us[c]);
		s[FUAV_OFF_STATUS_FLAGS] = st.flags | (link_armed ? FUAV_FLAG_LINK_ARMED : 0);
		put_u32(&s[FUAV_OFF_STATUS_PLAY_INDEX], st.play_index);
		put_u32(&s[FUAV_OFF_STATUS_N_FRAMES], st.n_frames);
		s[FUAV_OFF_STATUS_BUFFERED] = st.buffered;
		put_u16(&s[FUAV_OFF_STATUS_FRAMES_OK], frames_ok);
		put_u16(&s[FUAV_OFF_STATUS_FRAMES_DROPPED], frames_dropped);
		put_u16(&s[FUAV_OFF_STATUS_SEQ_GAPS], seq_gaps);
		put_u16(&s[FUAV_OFF_STATUS_UNDERRUNS], st.underruns);
		put_u16(&s[FUAV_OFF_STATUS_WATCHDOG_TRIPS], watchdog_trips);
		put_u32(&s[FUAV_OFF_STATUS_UPTIME_MS], st.periods * (FUAV_PERIOD_US / 1000u));
		send_frame(FUAV_MSG_STATUS, seq, s, sizeof s);
		return;
	}
	default:
		send_nak(seq, type, FUAV_ERR_UNKNOWN_TYPE, 0);
	}
}

/* COBS-decode enc[0..enc_len) into frame[]; returns the decoded length or -1. */
static int16_t cobs_decode(void)
{
	uint8_t i = 0, n = 0;
	while (i < enc_len) {
		uint8_t code = enc[i];
		if (code == 0 || (uint16_t)i + code > enc_len)
			return -1;
		for (uint8_t k = 1; k < code; k++) {
			if (n >= sizeof frame)
				return -1;
			frame[n++] = enc[i + k];
		}
		i = (uint8_t)(i + code);
		if (code < 0xFF && i < enc_len) {
			if (n >= sizeof frame)
				return -1;
			frame[n++] = 0;
		}
	}
	return n;
}

static void end_of_frame(void)
{
	if (enc_overflow) {
		dropped(0, 0, FUAV_ERR_FRAMING);
		return;
	}
	if (enc_len == 0)
		return; /* idle delimiters are allowed */
	int16_t n = cobs_decode();
	if (n < 0 || n < FUAV_HEADER_SIZE + FUAV_CRC_SIZE || n > FUAV_MAX_FRAME) {
		dropped(0, 0, FUAV_ERR_FRAMING);
		return;
	}
	uint8_t len = (uint8_t)n - FUAV_CRC_SIZE;
	uint16_t crc = FUAV_CRC_INIT;
	for (uint8_t i = 0; i < len; i++)
		crc = _crc_xmodem_update(crc, frame[i]);
	uint8_t seq = frame[2], type = frame[1];
	if (crc != (((uint16_t)frame[len] << 8) | frame[len + 1])) {
		dropped(seq, 0, FUAV_ERR_CRC);
		return;
	}
#ifdef FUAV_TEST_HOOKS
	if (type == 0x7E)
		for (;;) /* test build only: stall the main loop so the AVR watchdog must reset us */
			;
#endif
	if (frame[0] != FUAV_PROTOCOL_VERSION) {
		dropped(seq, type, FUAV_ERR_VERSION);
		return;
	}
	uint8_t plen = (uint8_t)(len - FUAV_HEADER_SIZE);
	if (type & 0x80 || (type > FUAV_MSG_SET_SAFE_POSE) || type == 0) {
		dropped(seq, type, FUAV_ERR_UNKNOWN_TYPE);
		return;
	}
	if (!expected_len(type, plen)) {
		dropped(seq, type, FUAV_ERR_LENGTH);
		return;
	}
	/* a valid frame: feed the link watchdog, account for sequence gaps, act */
	last_valid_us = pwm_micros();
	link_armed = 1;
	if (frames_ok != 0xFFFF)
		frames_ok++;
	if (have_seq && seq != expect_seq && seq_gaps != 0xFFFF)
		seq_gaps++;
	have_seq = 1;
	expect_seq = (uint8_t)(seq + 1);
	tx_seq_echo = seq;
	handle(type, seq, &frame[FUAV_HEADER_SIZE], plen);
}

void link_poll(void)
{
	if (rx_overrun) {
		ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { rx_overrun = 0; }
		enc_overflow = 1; /* the current frame lost bytes: drop it at its delimiter */
	}
	/* at most RX_BUDGET bytes per call, so the main loop (AVR watchdog reset, link watchdog)
	 * keeps running even when replies take longer to send than the requests took to arrive */
	for (uint8_t budget = RX_BUDGET; budget && rx_tail != rx_head; budget--) {
		uint8_t b = rx_ring[rx_tail];
		rx_tail = (uint8_t)((rx_tail + 1u) & RX_MASK);
		if (b == 0) {
			end_of_frame();
			enc_len = 0;
			enc_overflow = 0;
		} else if (!enc_overflow) {
			if (enc_len >= sizeof enc)
				enc_overflow = 1;
			else
				enc[enc_len++] = b;
		}
	}
}

void link_watchdog(void)
{
	if (!link_armed)
		return;
	if (pwm_micros() - last_valid_us >= FUAV_LINK_TIMEOUT_MS * 1000UL) {
		link_armed = 0;
		if (watchdog_trips != 0xFFFF)
			watchdog_trips++;
		pwm_enter_safe(safe_us);
	}
}
