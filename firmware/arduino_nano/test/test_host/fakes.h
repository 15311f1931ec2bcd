/*
 * fakes.h - host stand-ins for the three hardware seams (bus.h, uart.h,
 * nv.h): a scripted LIDAR-Lite v3 on a fake I2C bus, a fake UART and a
 * fake EEPROM. Global state (the seams are plain C functions); every test
 * starts with fakes_reset().
 */
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <string>
#include <vector>

extern "C" {
#include "nanolink.h"
#include "sha256.h"
#include "sign.h"
}

/* A LIDAR-Lite v3 as seen over I2C. Time comes from fake_now_ms. */
struct FakeLidar {
    uint8_t regs[256];          /* register file (0x02, 0x04, 0x1c matter) */
    uint32_t measure_ms = 0;    /* busy for this long after ACQ_COMMAND (if > 0) */
    int busy_polls = 1;         /* ...and for at least this many STATUS reads */
    bool hang = false;          /* busy forever */
    uint8_t status_or = 0;      /* bits OR'ed into STATUS (invalid 0x08, process error 0x40) */
    bool unhealthy = false;     /* health bit (0x20) clear */
    uint8_t high_or = 0;        /* bits OR'ed into the distance high byte */
    int nack_next = 0;          /* the next N transactions are not acknowledged */
    bool dead = false;          /* nothing answers */
    bool short_read = false;    /* reads return fewer bytes than asked */
    int nack_after_reset = 2;   /* transactions NACKed while restarting after a soft reset */
    uint8_t signal = 77;
    std::function<int(uint32_t)> distance;  /* cm at a time; default 200 */

    /* observations */
    int resets = 0;
    int acq_bias = 0;
    int acq_nobias = 0;
    int config_writes = 0;      /* writes to 0x02/0x04/0x1c */
    int reads_8f = 0;
    std::vector<int> acq_log;   /* 3 or 4, per measurement started */
    bool measuring = false;

    /* internal */
    uint32_t started_ms = 0;
    int polls_left = 0;
    uint16_t current = 0;
    int restarting = 0;
};

extern FakeLidar fake_lidar;
extern uint32_t fake_now_ms;

/* UART: everything written, and what the tests want received. */
extern std::vector<uint8_t> fake_uart_tx;
extern std::deque<uint8_t> fake_uart_rx;
extern uint16_t fake_uart_rx_lost; /* what uart_rx_lost() says */
extern int fake_uart_room;    /* bytes accepted per uart_tx_room() call; < 0: 255 */

/* EEPROM (1 KB, erased = 0xFF). */
extern uint8_t fake_nv[1024];
extern bool fake_nv_broken;   /* writes are silently lost */
extern int fake_nv_writes;

void fakes_reset();

/* Decode everything in fake_uart_tx (and clear it when consume). */
struct Frame {
    uint8_t msgid;
    uint8_t seq;
    std::vector<uint8_t> payload;
};
std::vector<Frame> uart_frames(bool consume = true, nl_decoder_t *stats = nullptr);

/* Decodes fake_uart_tx incrementally. */
struct UartReader {
    nl_decoder_t d;
    size_t pos = 0;
    std::vector<Frame> got;
    UartReader() { nl_decoder_init(&d); }
    static void on(void *ctx, const nl_frame_t *f)
    {
        static_cast<UartReader *>(ctx)->got.push_back(
            Frame{f->msgid, f->seq, std::vector<uint8_t>(f->payload, f->payload + f->len)});
    }
    std::vector<Frame> take()
    {
        for (; pos < fake_uart_tx.size(); pos++)
            nl_decoder_feed(&d, fake_uart_tx[pos], on, this);
        std::vector<Frame> out;
        out.swap(got);
        return out;
    }
};

/* The link key fakes_reset() puts into the fake EEPROM (sign.h's record), and the timestamp
 * of the last frame sign_frame() made (it counts up from 1000). */
extern const uint8_t fake_key[NL_KEY_BYTES];
extern uint64_t fake_stamp;
void fake_provision_key(const uint8_t *key);

/* Sign an unsigned downlink frame the way the ground station does (SPEC.md 11); stamp 0: the
 * next fake_stamp. */
std::vector<uint8_t> sign_frame(const std::vector<uint8_t> &unsigned_frame, uint8_t link_id = 1, uint64_t stamp = 0,
                                const uint8_t *key = fake_key);
std::vector<uint8_t> unsigned_set_mode(uint8_t seq, uint8_t mode);
std::vector<uint8_t> unsigned_ping(uint8_t seq);
std::vector<uint8_t> unsigned_set_key(uint8_t seq, const uint8_t *key);

/* Build a downlink frame, signed with fake_key, link 1, the next timestamp. */
std::vector<uint8_t> frame_set_mode(uint8_t seq, uint8_t mode);
std::vector<uint8_t> frame_set_config(uint8_t seq, const nl_set_config_t &c);
std::vector<uint8_t> frame_get_config(uint8_t seq);
std::vector<uint8_t> frame_ping(uint8_t seq);
void uart_inject(const std::vector<uint8_t> &bytes);
