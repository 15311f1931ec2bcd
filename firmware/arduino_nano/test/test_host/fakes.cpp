/* fakes.cpp - see fakes.h. */
#include "fakes.h"

#include <cstring>

extern "C" {
#include "bus.h"
#include "config.h"
#include "lidar.h"
#include "nv.h"
#include "uart.h"
}

FakeLidar fake_lidar;
uint32_t fake_now_ms;
std::vector<uint8_t> fake_uart_tx;
std::deque<uint8_t> fake_uart_rx;
uint16_t fake_uart_rx_lost;
int fake_uart_room;
uint8_t fake_nv[1024];
bool fake_nv_broken;
int fake_nv_writes;

static void lidar_power_on(FakeLidar &l)
{
    std::memset(l.regs, 0, sizeof l.regs);
    l.regs[LIDAR_REG_SIG_COUNT_VAL] = 0x80;
    l.regs[LIDAR_REG_ACQ_CONFIG] = 0x08;
    l.regs[LIDAR_REG_THRESHOLD_BYPASS] = 0x00;
    l.measuring = false;
}

const uint8_t fake_key[NL_KEY_BYTES] = {0,  1,  2,  3,  4,  5,  6,  7,  8,  9,  10, 11, 12, 13, 14, 15,
                                        16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31};
uint64_t fake_stamp;

void fakes_reset()
{
    fake_lidar = FakeLidar();
    lidar_power_on(fake_lidar);
    fake_now_ms = 0;
    fake_uart_tx.clear();
    fake_uart_rx.clear();
    fake_uart_room = -1;
    fake_uart_rx_lost = 0;
    std::memset(fake_nv, 0xFF, sizeof fake_nv);
    fake_nv_broken = false;
    fake_provision_key(fake_key);
    fake_nv_writes = 0;
    fake_stamp = 1000;
}

void fake_provision_key(const uint8_t *key)
{
    sign_t s;
    sign_init(&s, 0, 0);
    sign_set_key(&s, key);
}

static uint8_t lidar_transaction_fails(FakeLidar &l, uint8_t addr)
{
    if (addr != LIDAR_I2C_ADDR)
        return BUS_ERR_NACK_ADDR;
    if (l.dead)
        return BUS_ERR_NACK_ADDR;
    if (l.nack_next > 0) {
        l.nack_next--;
        return BUS_ERR_NACK_ADDR;
    }
    if (l.restarting > 0) {
        l.restarting--;
        return BUS_ERR_NACK_ADDR;
    }
    return BUS_OK;
}

extern "C" uint8_t bus_write(uint8_t addr, uint8_t reg, uint8_t val)
{
    FakeLidar &l = fake_lidar;
    uint8_t rc = lidar_transaction_fails(l, addr);
    if (rc)
        return rc;
    if (reg == LIDAR_REG_ACQ_COMMAND) {
        if (val == LIDAR_CMD_RESET) {
            l.resets++;
            lidar_power_on(l);
            l.restarting = l.nack_after_reset;
        } else if (val == LIDAR_CMD_MEASURE_BIAS || val == LIDAR_CMD_MEASURE_NO_BIAS) {
            (val == LIDAR_CMD_MEASURE_BIAS ? l.acq_bias : l.acq_nobias)++;
            l.acq_log.push_back(val);
            l.measuring = true;
            l.started_ms = fake_now_ms;
            l.polls_left = l.busy_polls;
            int d = l.distance ? l.distance(fake_now_ms) : 200;
            if (d < 0)
                d = 0;
            l.current = (uint16_t)d;
        }
        return BUS_OK;
    }
    if (reg == LIDAR_REG_SIG_COUNT_VAL || reg == LIDAR_REG_ACQ_CONFIG || reg == LIDAR_REG_THRESHOLD_BYPASS)
        l.config_writes++;
    l.regs[reg] = val;
    return BUS_OK;
}

extern "C" uint8_t bus_read(uint8_t addr, uint8_t reg, uint8_t *buf, uint8_t n)
{
    FakeLidar &l = fake_lidar;
    uint8_t rc = lidar_transaction_fails(l, addr);
    if (rc)
        return rc;
    if (l.short_read)
        return BUS_ERR_SHORT_READ;
    if (reg == LIDAR_REG_STATUS && n == 1) {
        bool busy = l.measuring &&
                    (l.hang || l.polls_left > 0 || (uint32_t)(fake_now_ms - l.started_ms) < l.measure_ms);
        if (l.polls_left > 0)
            l.polls_left--;
        if (!busy)
            l.measuring = false;
        buf[0] = (uint8_t)((busy ? LIDAR_STATUS_BUSY : 0) | (l.unhealthy ? 0 : LIDAR_STATUS_HEALTH) | l.status_or);
        return BUS_OK;
    }
    if (reg == LIDAR_REG_FULL_DELAY && n == 2) {
        l.reads_8f++;
        buf[0] = (uint8_t)((l.current >> 8) | l.high_or);
        buf[1] = (uint8_t)(l.current & 0xFF);
        return BUS_OK;
    }
    if (reg == LIDAR_REG_PEAK_CORR && n == 1) {
        buf[0] = l.signal;
        return BUS_OK;
    }
    for (uint8_t i = 0; i < n; i++)
        buf[i] = l.regs[(uint8_t)(reg + i)];
    return BUS_OK;
}

extern "C" uint8_t uart_tx_room(void)
{
    return fake_uart_room < 0 ? 255 : (uint8_t)fake_uart_room;
}

extern "C" void uart_tx_byte(uint8_t b)
{
    fake_uart_tx.push_back(b);
}

extern "C" uint16_t uart_rx_lost(void)
{
    return fake_uart_rx_lost;
}

extern "C" int16_t uart_rx_byte(void)
{
    if (fake_uart_rx.empty())
        return -1;
    uint8_t b = fake_uart_rx.front();
    fake_uart_rx.pop_front();
    return b;
}

extern "C" uint8_t nv_read(uint16_t addr)
{
    return fake_nv[addr % sizeof fake_nv];
}

extern "C" void nv_update(uint16_t addr, uint8_t value)
{
    if (fake_nv[addr % sizeof fake_nv] == value)
        return;
    fake_nv_writes++;
    if (!fake_nv_broken)
        fake_nv[addr % sizeof fake_nv] = value;
}

static void collect(void *ctx, const nl_frame_t *f)
{
    auto *out = static_cast<std::vector<Frame> *>(ctx);
    out->push_back(Frame{f->msgid, f->seq, std::vector<uint8_t>(f->payload, f->payload + f->len)});
}

std::vector<Frame> uart_frames(bool consume, nl_decoder_t *stats)
{
    std::vector<Frame> out;
    nl_decoder_t d;
    nl_decoder_init(&d);
    for (uint8_t b : fake_uart_tx)
        nl_decoder_feed(&d, b, collect, &out);
    if (stats)
        *stats = d;
    if (consume)
        fake_uart_tx.clear();
    return out;
}

static std::vector<uint8_t> finish(uint8_t *f, uint8_t len)
{
    return std::vector<uint8_t>(f, f + len);
}

std::vector<uint8_t> sign_frame(const std::vector<uint8_t> &unsigned_frame, uint8_t link_id, uint64_t stamp,
                                const uint8_t *key)
{
    if (stamp == 0)
        stamp = ++fake_stamp;
    uint8_t len = unsigned_frame.at(1), msgid = unsigned_frame.at(4), expected, extra;
    nl_message_info(msgid, &expected, &extra);
    uint8_t f[NL_MAX_FRAME];
    std::memcpy(f, unsigned_frame.data(), NL_HEADER_LEN + len);
    uint8_t *p = f + NL_HEADER_LEN + len;
    p[0] = link_id;
    for (int i = 0; i < NL_SIGN_STAMP_LEN; i++)
        p[1 + i] = static_cast<uint8_t>(stamp >> (8 * i));
    f[1] = static_cast<uint8_t>(len + NL_SIGNATURE_LEN); /* the mac covers the final LEN */
    uint8_t mac[SHA256_DIGEST_LEN];
    hmac_sha256(key, NL_KEY_BYTES, f + 1, static_cast<uint16_t>(NL_HEADER_LEN - 1 + len + 7), mac);
    std::memcpy(p + 7, mac, NL_SIGN_MAC_LEN);
    return finish(f, nl_finish_frame(f, unsigned_frame.at(3), msgid, static_cast<uint8_t>(len + NL_SIGNATURE_LEN), extra));
}

std::vector<uint8_t> unsigned_set_mode(uint8_t seq, uint8_t mode)
{
    uint8_t f[NL_MAX_FRAME];
    nl_set_mode_t m{mode};
    return finish(f, nl_pack_set_mode(f, seq, &m));
}

std::vector<uint8_t> unsigned_ping(uint8_t seq)
{
    uint8_t f[NL_MAX_FRAME];
    nl_ping_t m{0};
    return finish(f, nl_pack_ping(f, seq, &m));
}

std::vector<uint8_t> unsigned_set_key(uint8_t seq, const uint8_t *key)
{
    uint8_t f[NL_MAX_FRAME];
    std::memcpy(f + NL_HEADER_LEN, key, NL_KEY_BYTES); /* the u32 words are the key bytes, little-endian */
    return finish(f, nl_finish_frame(f, seq, NL_MSG_SET_KEY, NL_SET_KEY_LEN, NL_SET_KEY_CRC_EXTRA));
}

std::vector<uint8_t> frame_set_mode(uint8_t seq, uint8_t mode)
{
    return sign_frame(unsigned_set_mode(seq, mode));
}

std::vector<uint8_t> frame_set_config(uint8_t seq, const nl_set_config_t &c)
{
    uint8_t f[NL_MAX_FRAME];
    return sign_frame(finish(f, nl_pack_set_config(f, seq, &c)));
}

std::vector<uint8_t> frame_get_config(uint8_t seq)
{
    uint8_t f[NL_MAX_FRAME];
    nl_get_config_t m{0};
    return sign_frame(finish(f, nl_pack_get_config(f, seq, &m)));
}

std::vector<uint8_t> frame_ping(uint8_t seq)
{
    return sign_frame(unsigned_ping(seq));
}

void uart_inject(const std::vector<uint8_t> &bytes)
{
    for (uint8_t b : bytes)
        fake_uart_rx.push_back(b);
}
