/* link.h - UART (115200 baud, 8N1, U2X) with an interrupt-driven receive ring, COBS framing,
 * CRC-16/CCITT-FALSE and the message dispatch of PROTOCOL.md. */
#ifndef FUAV_LINK_H
#define FUAV_LINK_H

#include <stdint.h>

void link_init(uint8_t reset_flags);
/* The pose to boot into: the last configured safe pose if it survived the reset, else 1500 us. */
const uint16_t *link_boot_pose(void);
/* Handle every received byte; call from the main loop as often as possible. */
void link_poll(void);
/* Link watchdog: moves to the safe pose after FUAV_LINK_TIMEOUT_MS without a valid frame. */
void link_watchdog(void);

#endif
