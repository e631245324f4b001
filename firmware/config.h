/* Compile-time options of the firmware. Override with -D on the command
 * line (e.g. make firmware FW_DEFS=-DFW_HBRIDGE_L298N=1). */
#ifndef FW_CONFIG_H
#define FW_CONFIG_H

/* Which image (not FW_IMAGE_HIL: that is protocol.h's fw_image value):
 * 0 the rig (real I/O), 1 HIL (sim_c on the board, no rig I/O;
 * built with sim_c/, see firmware/README.md). */
#ifndef FW_BUILD_HIL
#define FW_BUILD_HIL 0
#endif

#define FW_VERSION_MAJOR 0
#define FW_VERSION_MINOR 3

/* H-bridge type: exactly one of them. */
#if !defined(FW_HBRIDGE_BTS7960) && !defined(FW_HBRIDGE_L298N)
#define FW_HBRIDGE_BTS7960 1
#endif
#if defined(FW_HBRIDGE_BTS7960) && defined(FW_HBRIDGE_L298N)
#error "choose one H-bridge: FW_HBRIDGE_BTS7960 or FW_HBRIDGE_L298N"
#endif

/* First 8 hex digits of the git commit, set by the build. */
#ifndef FW_BUILD_ID
#define FW_BUILD_ID 0x00000000UL
#endif

/* UART ring buffers (powers of two, at most 256). The HIL image's RX ring
 * is smaller, for the model's RAM: a command frame is at most 11 bytes and
 * the host waits for each reply. */
#if FW_BUILD_HIL
#define UART_RX_SIZE 64u
#else
#define UART_RX_SIZE 128u
#endif
#define UART_TX_SIZE 256u
/* Telemetry is only queued when this much TX space stays free for replies. */
#define TX_REPLY_RESERVE 40u

/* Watchdog period (avr/wdt.h constant). */
#define FW_WDT_PERIOD WDTO_120MS

/* Speed estimate: with no encoder edge for this long the speed is zero. */
#define ENC_STALE_MS 500u

#endif
