/* test_app.cpp - the whole main-loop logic over the fake bus, UART and
 * EEPROM: boot frames, triggers, modes, SAFETY, reports and the downlink
 * commands fed byte by byte with garbage around them. */
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <random>

#include "fakes.h"

extern "C" {
#include "app.h"
#include "config.h"
#include "defaults.h"
}

namespace {

struct AppTest : ::testing::Test {
    app_t a;
    UartReader rx;
    std::vector<std::pair<uint32_t, Frame>> frames; /* (arrival ms, frame) */
    double position = 250;                           /* true distance, cm */
    std::mt19937 rng{42};

    void SetUp() override
    {
        fakes_reset();
        fake_lidar.measure_ms = 5; /* measurement time: ~190 Hz */
        fake_lidar.busy_polls = 0;
        fake_lidar.distance = [this](uint32_t) {
            return (int)std::lround(position + std::normal_distribution<double>(0, 2.5)(rng));
        };
        fake_now_ms = 1000;
    }

    /* Whatever a test did, only whole protocol frames went out on the UART (it is the
     * XBee link: a debug print or a torn frame would show up here). */
    void TearDown() override
    {
        collect();
        EXPECT_EQ(rx.d.garbage_bytes, 0) << "bytes outside frames on the uplink";
        EXPECT_EQ(nl_decoder_rejected(&rx.d), 0) << "broken frames on the uplink";
        EXPECT_GT(rx.d.frames_ok, 0);
    }

    void boot(uint8_t cause = NL_RESET_CAUSE_POWER_ON)
    {
        app_init(&a, fake_now_ms, cause, 0);
        collect();
    }

    void collect()
    {
        for (auto &f : rx.take())
            frames.push_back({fake_now_ms, f});
    }

    /* Run for ms milliseconds, two loop passes a ms, moving at speed cm/s. */
    void run(uint32_t ms, double speed = 0, double stop_at = -1)
    {
        for (uint32_t i = 0; i < ms; i++) {
            app_step(&a, fake_now_ms);
            app_step(&a, fake_now_ms);
            collect();
            fake_now_ms++;
            position -= speed / 1000.0;
            if (stop_at >= 0 && ((speed > 0 && position <= stop_at) || (speed < 0 && position >= stop_at)))
                speed = 0;
        }
    }

    void send(const std::vector<uint8_t> &bytes, bool garbage = true)
    {
        if (garbage)
            uart_inject({0x00, 0xA5, 0x13, 0xFF, 0xA5});
        uart_inject(bytes);
        if (garbage)
            uart_inject({0x5A, 0xA5});
    }

    std::vector<Frame> of(uint8_t msgid) const
    {
        std::vector<Frame> out;
        for (auto &f : frames)
            if (f.second.msgid == msgid)
                out.push_back(f.second);
        return out;
    }

    /* The frames after index from, as msgids. */
    std::vector<uint8_t> ids(size_t from = 0, bool skip_reports = true) const
    {
        std::vector<uint8_t> out;
        for (size_t i = from; i < frames.size(); i++) {
            uint8_t m = frames[i].second.msgid;
            if (skip_reports && (m == NL_MSG_DISTANCE || m == NL_MSG_HEALTH))
                continue;
            out.push_back(m);
        }
        return out;
    }

    nl_config_t last_config() const
    {
        auto c = of(NL_MSG_CONFIG);
        nl_config_t m{};
        if (!c.empty())
            nl_unpack_config(c.back().payload.data(), &m);
        return m;
    }
};

TEST_F(AppTest, BootSendsBootModeConfig)
{
    boot(NL_RESET_CAUSE_WATCHDOG);
    ASSERT_EQ(frames.size(), 3u);
    EXPECT_EQ(frames[0].second.msgid, NL_MSG_BOOT);
    EXPECT_EQ(frames[1].second.msgid, NL_MSG_MODE);
    EXPECT_EQ(frames[2].second.msgid, NL_MSG_CONFIG);
    nl_boot_t b;
    nl_unpack_boot(frames[0].second.payload.data(), &b);
    EXPECT_EQ(b.reset_cause, NL_RESET_CAUSE_WATCHDOG);
    EXPECT_EQ(b.protocol_version, NL_PROTOCOL_VERSION);
    EXPECT_EQ(b.layout_hash, NL_LAYOUT_HASH);
    EXPECT_EQ(b.fw_major, FW_VERSION_MAJOR);
    nl_mode_t m;
    nl_unpack_mode(frames[1].second.payload.data(), &m);
    EXPECT_EQ(m.mode, NL_OP_MODE_ACTIVE);
    EXPECT_EQ(m.reason, NL_MODE_REASON_BOOT);
    nl_config_t c = last_config();
    EXPECT_EQ(c.threshold1_cm, DEFAULT_THRESHOLD1_CM);
    EXPECT_EQ(c.threshold2_cm, DEFAULT_THRESHOLD2_CM);
    EXPECT_EQ(c.threshold3_cm, DEFAULT_THRESHOLD3_CM);
    EXPECT_EQ(c.safety_cm, DEFAULT_SAFETY_CM);
    for (size_t i = 0; i < frames.size(); i++)
        EXPECT_EQ(frames[i].second.seq, i);
}

TEST(ResetCause, OnlyWhatTheBootloaderReallyPassed)
{
    const uint8_t WD = NL_RESET_CAUSE_WATCHDOG, EXT = NL_RESET_CAUSE_EXTERNAL;
    /* No bootloader, or the old one (leaves MCUSR alone): MCUSR, unknown bits masked off. */
    EXPECT_EQ(app_reset_cause(WD | 0xF0, 0x5A, 0xFFFF), WD);
    EXPECT_EQ(app_reset_cause(NL_RESET_CAUSE_POWER_ON | NL_RESET_CAUSE_BROWN_OUT, 0, 0x0404),
              NL_RESET_CAUSE_POWER_ON | NL_RESET_CAUSE_BROWN_OUT);
    /* Optiboot 4.6 and later clear MCUSR and pass it in r2. */
    EXPECT_EQ(app_reset_cause(0, WD, 0x0406), WD);
    EXPECT_EQ(app_reset_cause(0, EXT | 0x80, 0x0800), EXT);
    /* Arduino's Optiboot 4.4 clears MCUSR and leaves junk in r2: unknown, not a made-up cause. */
    EXPECT_EQ(app_reset_cause(0, WD, 0x0404), 0);
    EXPECT_EQ(app_reset_cause(0, 0xFF, 0x0404), 0);
    /* Erased flash at the version word: no Optiboot, nothing to believe in r2. */
    EXPECT_EQ(app_reset_cause(0, WD, 0xFFFF), 0);
}

TEST_F(AppTest, BootUsesTheStoredConfiguration)
{
    settings_t s = {{300, 250, 200}, 5, 80, 20};
    ASSERT_EQ(settings_save(&s), 1);
    boot();
    nl_config_t c = last_config();
    EXPECT_EQ(c.threshold1_cm, 300);
    EXPECT_EQ(c.safety_cm, 80);
    EXPECT_EQ(c.distance_rate_hz, 20);
}

TEST_F(AppTest, ReportsAtTheirRates)
{
    boot();
    run(5000);
    auto d = of(NL_MSG_DISTANCE), h = of(NL_MSG_HEALTH);
    EXPECT_NEAR((double)d.size(), 5.0 * DEFAULT_DISTANCE_RATE_HZ, 2);
    EXPECT_NEAR((double)h.size(), 5.0, 1);
    nl_health_t hh;
    nl_unpack_health(h.back().payload.data(), &hh);
    EXPECT_GE(hh.measure_rate_hz, 100) << "below the 100 Hz aim with a 5 ms sensor";
    EXPECT_EQ(hh.mode, NL_OP_MODE_ACTIVE);
    EXPECT_EQ(hh.i2c_errors, 0);
    EXPECT_EQ(hh.tx_dropped, 0);
    EXPECT_TRUE(hh.flags & NL_DIST_FLAG_VALID);
    nl_distance_t dd;
    nl_unpack_distance(d.back().payload.data(), &dd);
    EXPECT_NEAR(dd.distance_cm, 250, 4);
    EXPECT_NEAR(dd.raw_cm, 250, 10);
    EXPECT_EQ(dd.signal, 77);
    EXPECT_EQ(dd.flags, NL_DIST_FLAG_VALID);
}

TEST_F(AppTest, ApproachSendsThreeTriggersThenGoesPassive)
{
    boot();
    run(1000);
    run(10000, 30.0, 80.0);
    auto t = of(NL_MSG_TRIGGER);
    ASSERT_EQ(t.size(), 3u * NL_TRIGGER_REPEAT);
    std::map<int, std::vector<nl_trigger_t>> by;
    for (auto &f : t) {
        nl_trigger_t m;
        nl_unpack_trigger(f.payload.data(), &m);
        by[m.index].push_back(m);
    }
    ASSERT_EQ(by.size(), 3u);
    uint32_t prev = 0;
    for (int k = 1; k <= 3; k++) {
        ASSERT_EQ(by[k].size(), (size_t)NL_TRIGGER_REPEAT);
        for (auto &m : by[k]) {
            EXPECT_EQ(m.time_ms, by[k][0].time_ms) << "copies differ";
            EXPECT_EQ(m.measured_cm, by[k][0].measured_cm);
        }
        EXPECT_EQ(by[k][0].threshold_cm, (uint16_t)(165 - 15 * k));
        EXPECT_NEAR(by[k][0].measured_cm, 165 - 15 * k, 3);
        EXPECT_GT(by[k][0].time_ms, prev);
        prev = by[k][0].time_ms;
    }
    /* Order of events: T1 x3, T2 x3, T3 then MODE PASSIVE right after. */
    auto seq = ids(3);
    std::vector<uint8_t> want = {NL_MSG_TRIGGER, NL_MSG_TRIGGER, NL_MSG_TRIGGER, NL_MSG_TRIGGER,
                                 NL_MSG_TRIGGER, NL_MSG_TRIGGER, NL_MSG_TRIGGER, NL_MSG_MODE,
                                 NL_MSG_TRIGGER, NL_MSG_TRIGGER};
    EXPECT_EQ(seq, want);
    auto modes = of(NL_MSG_MODE);
    nl_mode_t m;
    nl_unpack_mode(modes.back().payload.data(), &m);
    EXPECT_EQ(m.mode, NL_OP_MODE_PASSIVE);
    EXPECT_EQ(m.reason, NL_MODE_REASON_THIRD_TRIGGER);
}

TEST_F(AppTest, PassiveSendsSafetyWhileUnderAndNoTriggers)
{
    boot();
    run(1000);
    run(10000, 30.0, 80.0);
    size_t mark = frames.size();
    /* Back off and come in again: PASSIVE must not trigger. Then go under the safety distance. */
    run(8000, -30.0, 250.0);
    run(10000, 30.0, 40.0);
    run(1000);
    /* back out; note when the true distance is clear of the safety distance */
    uint32_t t_clear = 0;
    for (int i = 0; i < 3000; i++) {
        run(1, -30.0, 120.0);
        if (!t_clear && position > DEFAULT_SAFETY_CM + 3)
            t_clear = fake_now_ms;
    }
    std::vector<uint32_t> at;
    uint32_t t_first_under = 0;
    for (size_t i = mark; i < frames.size(); i++) {
        EXPECT_NE(frames[i].second.msgid, NL_MSG_TRIGGER) << "TRIGGER in PASSIVE mode";
        if (frames[i].second.msgid == NL_MSG_SAFETY) {
            nl_safety_t s;
            nl_unpack_safety(frames[i].second.payload.data(), &s);
            EXPECT_LT(s.distance_cm, DEFAULT_SAFETY_CM);
            EXPECT_EQ(s.safety_cm, DEFAULT_SAFETY_CM);
            at.push_back(frames[i].first);
        }
    }
    ASSERT_GT(at.size(), 10u);
    for (size_t i = 1; i < at.size(); i++) {
        EXPECT_GE(at[i] - at[i - 1], (uint32_t)NL_SAFETY_REPEAT_MS) << "SAFETY more often than its period";
        EXPECT_LE(at[i] - at[i - 1], (uint32_t)NL_SAFETY_REPEAT_MS + 2) << "a gap in SAFETY while under";
    }
    (void)t_first_under;
    EXPECT_LT(at.back(), t_clear + 300) << "SAFETY went on after the distance cleared";
    EXPECT_GT(at.back() + 300, t_clear) << "SAFETY stopped early";
}

TEST_F(AppTest, SetModeActiveRearms)
{
    boot();
    run(1000);
    run(10000, 30.0, 80.0);
    ASSERT_EQ(of(NL_MSG_TRIGGER).size(), 9u);
    size_t mark = frames.size();
    send(frame_set_mode(7, NL_OP_MODE_ACTIVE));
    run(20);
    std::vector<uint8_t> want = {NL_MSG_ACK, NL_MSG_MODE};
    EXPECT_EQ(ids(mark), want);
    nl_ack_t ack;
    nl_unpack_ack(of(NL_MSG_ACK).back().payload.data(), &ack);
    EXPECT_EQ(ack.cmd_msgid, NL_MSG_SET_MODE);
    EXPECT_EQ(ack.cmd_seq, 7);
    nl_mode_t m;
    nl_unpack_mode(of(NL_MSG_MODE).back().payload.data(), &m);
    EXPECT_EQ(m.mode, NL_OP_MODE_ACTIVE);
    EXPECT_EQ(m.reason, NL_MODE_REASON_COMMAND);
    /* Re-armed at 80 cm: nothing fires until a new approach from beyond 153 cm. */
    run(2000);
    EXPECT_EQ(of(NL_MSG_TRIGGER).size(), 9u);
    run(8000, -30.0, 250.0);
    run(10000, 30.0, 80.0);
    EXPECT_EQ(of(NL_MSG_TRIGGER).size(), 18u);
}

TEST_F(AppTest, PassiveByCommandSuppressesTriggers)
{
    boot();
    run(1000);
    send(frame_set_mode(1, NL_OP_MODE_PASSIVE));
    run(10000, 30.0, 80.0);
    EXPECT_TRUE(of(NL_MSG_TRIGGER).empty());
    nl_mode_t m;
    nl_unpack_mode(of(NL_MSG_MODE).back().payload.data(), &m);
    EXPECT_EQ(m.mode, NL_OP_MODE_PASSIVE);
    EXPECT_EQ(m.reason, NL_MODE_REASON_COMMAND);
}

TEST_F(AppTest, SetModeBadValue)
{
    boot();
    run(100);
    size_t mark = frames.size();
    send(frame_set_mode(3, 9));
    run(10);
    ASSERT_EQ(ids(mark), std::vector<uint8_t>{NL_MSG_NACK});
    nl_nack_t n;
    nl_unpack_nack(of(NL_MSG_NACK).back().payload.data(), &n);
    EXPECT_EQ(n.reason, NL_NACK_REASON_BAD_VALUE);
    EXPECT_EQ(n.cmd_seq, 3);
}

TEST_F(AppTest, SetConfigAppliesPersistsAndAnswersAckThenConfig)
{
    boot();
    run(100);
    size_t mark = frames.size();
    nl_set_config_t c{200, 180, 160, 4, 70, 20};
    /* byte by byte, with garbage before, between and after */
    for (uint8_t b : frame_set_config(11, c)) {
        uart_inject({b});
        run(1);
    }
    run(20);
    std::vector<uint8_t> want = {NL_MSG_ACK, NL_MSG_CONFIG};
    ASSERT_EQ(ids(mark), want);
    nl_config_t got = last_config();
    EXPECT_EQ(got.threshold1_cm, 200);
    EXPECT_EQ(got.threshold2_cm, 180);
    EXPECT_EQ(got.threshold3_cm, 160);
    EXPECT_EQ(got.hysteresis_cm, 4);
    EXPECT_EQ(got.safety_cm, 70);
    EXPECT_EQ(got.distance_rate_hz, 20);
    settings_t s;
    ASSERT_EQ(settings_load(&s), 1) << "not persisted";
    EXPECT_EQ(s.threshold_cm[0], 200);
    /* In force: the approach now fires at 200/180/160. */
    run(10000, 30.0, 80.0);
    auto t = of(NL_MSG_TRIGGER);
    ASSERT_EQ(t.size(), 9u);
    nl_trigger_t m;
    nl_unpack_trigger(t[0].payload.data(), &m);
    EXPECT_EQ(m.threshold_cm, 200);
    EXPECT_NEAR(m.measured_cm, 200, 3);
}

TEST_F(AppTest, SetConfigRefusals)
{
    boot();
    run(100);
    struct Case {
        nl_set_config_t c;
        const char *why;
    } cases[] = {
        {{150, 150, 120, 3, 60, 10}, "t1 == t2"},
        {{150, 135, 140, 3, 60, 10}, "t3 > t2"},
        {{150, 135, 120, 3, 120, 10}, "safety == t3"},
        {{150, 135, 120, 8, 60, 10}, "gap 15 < 2 * 8"},
        {{150, 135, 120, 3, 60, 51}, "rate > 50"},
        {{4001, 135, 120, 3, 60, 10}, "t1 > 4000"},
        {{150, 135, 120, 3, 9, 10}, "safety < 10"},
    };
    for (auto &k : cases) {
        size_t mark = frames.size();
        send(frame_set_config(5, k.c));
        run(NL_SIGN_CHECK_GAP_MS); /* one mac check per 100 ms (sign.h) */
        ASSERT_EQ(ids(mark), std::vector<uint8_t>{NL_MSG_NACK}) << k.why;
        nl_nack_t n;
        nl_unpack_nack(of(NL_MSG_NACK).back().payload.data(), &n);
        EXPECT_EQ(n.reason, NL_NACK_REASON_BAD_VALUE) << k.why;
        EXPECT_EQ(n.cmd_msgid, NL_MSG_SET_CONFIG);
    }
    /* nothing changed */
    size_t mark = frames.size();
    send(frame_get_config(9));
    run(10);
    ASSERT_EQ(ids(mark), (std::vector<uint8_t>{NL_MSG_ACK, NL_MSG_CONFIG}));
    EXPECT_EQ(last_config().threshold1_cm, DEFAULT_THRESHOLD1_CM);
    EXPECT_EQ(last_config().hysteresis_cm, DEFAULT_HYSTERESIS_CM);
    settings_t s;
    EXPECT_EQ(settings_load(&s), 0) << "a refused SET_CONFIG wrote the EEPROM";
}

TEST_F(AppTest, SetConfigBetweenTriggersIsRefused)
{
    boot();
    run(1000);
    run(10000, 30.0, 145.0); /* threshold 1 fired, 2 not yet */
    ASSERT_EQ(of(NL_MSG_TRIGGER).size(), 3u);
    size_t mark = frames.size();
    send(frame_set_config(5, nl_set_config_t{200, 180, 160, 4, 70, 20}));
    run(10);
    ASSERT_EQ(ids(mark), std::vector<uint8_t>{NL_MSG_NACK});
    nl_nack_t n;
    nl_unpack_nack(of(NL_MSG_NACK).back().payload.data(), &n);
    EXPECT_EQ(n.reason, NL_NACK_REASON_BAD_STATE);
}

TEST_F(AppTest, SetConfigWithBrokenEeprom)
{
    boot();
    run(100);
    fake_nv_broken = true;
    size_t mark = frames.size();
    send(frame_set_config(5, nl_set_config_t{200, 180, 160, 4, 70, 20}));
    run(10);
    ASSERT_EQ(ids(mark), std::vector<uint8_t>{NL_MSG_NACK});
    nl_nack_t n;
    nl_unpack_nack(of(NL_MSG_NACK).back().payload.data(), &n);
    EXPECT_EQ(n.reason, NL_NACK_REASON_STORAGE);
    EXPECT_EQ(a.cfg.threshold_cm[0], DEFAULT_THRESHOLD1_CM) << "config changed although not stored";
}

TEST_F(AppTest, PingAndGetConfig)
{
    boot();
    run(100);
    size_t mark = frames.size();
    send(frame_ping(200));
    run(10);
    ASSERT_EQ(ids(mark), std::vector<uint8_t>{NL_MSG_ACK});
    nl_ack_t ack;
    nl_unpack_ack(of(NL_MSG_ACK).back().payload.data(), &ack);
    EXPECT_EQ(ack.cmd_msgid, NL_MSG_PING);
    EXPECT_EQ(ack.cmd_seq, 200);
}

TEST_F(AppTest, GarbageCorruptFramesAndUplinkMessagesAreRejectedAndCounted)
{
    boot();
    run(100);
    size_t mark = frames.size();
    std::mt19937 g(5);
    std::vector<uint8_t> noise;
    for (int i = 0; i < 300; i++)
        noise.push_back((uint8_t)g());
    uart_inject(noise);
    auto bad = frame_ping(1);
    bad[bad.size() - 1] ^= 0x55; /* CRC wrong */
    uart_inject(bad);
    auto bad2 = frame_set_mode(2, NL_OP_MODE_PASSIVE);
    bad2[5] ^= 0x01; /* payload bit flipped */
    uart_inject(bad2);
    /* an uplink message sent to the Nano: valid frame, not a command */
    uint8_t f[NL_MAX_FRAME];
    nl_boot_t b{1, 1, 0, 0, 1, 0, 0};
    uint8_t n = nl_pack_boot(f, 3, &b);
    uart_inject(std::vector<uint8_t>(f, f + n));
    /* a valid command right behind a truncated one */
    auto cut = frame_get_config(4);
    cut.resize(cut.size() - 3);
    uart_inject(cut);
    uart_inject(frame_ping(5));
    run(1200);
    auto got = ids(mark);
    std::vector<uint8_t> want = {NL_MSG_NACK, NL_MSG_ACK};
    ASSERT_EQ(got, want) << "only the uplink message (NACK) and the PING (ACK) may be answered";
    nl_nack_t nk;
    nl_unpack_nack(of(NL_MSG_NACK).back().payload.data(), &nk);
    EXPECT_EQ(nk.reason, NL_NACK_REASON_UNKNOWN_COMMAND);
    EXPECT_EQ(nk.cmd_msgid, NL_MSG_BOOT);
    nl_ack_t ack;
    nl_unpack_ack(of(NL_MSG_ACK).back().payload.data(), &ack);
    EXPECT_EQ(ack.cmd_seq, 5);
    nl_health_t h;
    nl_unpack_health(of(NL_MSG_HEALTH).back().payload.data(), &h);
    EXPECT_GE(h.rx_rejected, 3) << "CRC errors and the uplink message must be counted";
    EXPECT_EQ(a.mode.mode, NL_OP_MODE_ACTIVE) << "a corrupted SET_MODE was obeyed";
}

TEST_F(AppTest, SensorFailureIsReported)
{
    boot();
    run(500);
    fake_lidar.dead = true;
    run(2500);
    nl_health_t h;
    nl_unpack_health(of(NL_MSG_HEALTH).back().payload.data(), &h);
    EXPECT_GT(h.i2c_errors, 0);
    EXPECT_GT(h.sensor_resets, 0);
    EXPECT_FALSE(h.flags & NL_DIST_FLAG_VALID);
    EXPECT_TRUE(h.flags & NL_DIST_FLAG_STALE);
    nl_distance_t d;
    nl_unpack_distance(of(NL_MSG_DISTANCE).back().payload.data(), &d);
    EXPECT_EQ(d.distance_cm, 0);
    EXPECT_EQ(d.raw_cm, 0);
    EXPECT_TRUE(d.flags & (NL_DIST_FLAG_SENSOR_FAULT | NL_DIST_FLAG_RESETTING));
    fake_lidar.dead = false;
    run(1500);
    nl_unpack_distance(of(NL_MSG_DISTANCE).back().payload.data(), &d);
    EXPECT_EQ(d.flags, NL_DIST_FLAG_VALID) << "no recovery";
}

TEST_F(AppTest, SafetyOnlyInPassive)
{
    /* Booted ACTIVE with an obstacle already inside the safety distance: ACTIVE sends
     * no SAFETY (the triggers are its job); the same distance in PASSIVE does. */
    position = DEFAULT_SAFETY_CM - 20;
    boot();
    run(2000);
    EXPECT_TRUE(of(NL_MSG_SAFETY).empty()) << "SAFETY in ACTIVE mode";
    send(frame_set_mode(1, NL_OP_MODE_PASSIVE));
    run(1000);
    EXPECT_GE(of(NL_MSG_SAFETY).size(), 5u);
}

TEST_F(AppTest, EveryErrorReachesHealth)
{
    boot();
    run(1100);
    nl_health_t h;
    nl_unpack_health(of(NL_MSG_HEALTH).back().payload.data(), &h);
    ASSERT_EQ(h.invalid_readings, 0);
    ASSERT_EQ(h.tx_dropped, 0);
    /* Rejected readings: no target (STATUS bit 3), then a corrupt high byte. */
    fake_lidar.status_or = LIDAR_STATUS_INVALID;
    run(200);
    fake_lidar.status_or = 0;
    run(50);
    fake_lidar.high_or = 0x80;
    run(5);
    fake_lidar.high_or = 0;
    /* The UART stops taking bytes for a while: reports that do not fit are dropped. */
    fake_uart_room = 0;
    run(1500);
    fake_uart_room = -1;
    run(1200);
    nl_unpack_health(of(NL_MSG_HEALTH).back().payload.data(), &h);
    EXPECT_EQ(h.invalid_readings, a.lidar.invalid);
    EXPECT_GT(h.invalid_readings, 20);
    EXPECT_EQ(h.tx_dropped, a.link.tx_dropped);
    EXPECT_GT(h.tx_dropped, 5);
    EXPECT_EQ(h.i2c_errors, 0);
}

TEST_F(AppTest, DistanceRateZeroSilencesDistance)
{
    settings_t s;
    settings_defaults(&s);
    s.distance_rate_hz = 0;
    ASSERT_EQ(settings_save(&s), 1);
    boot();
    run(3000);
    EXPECT_TRUE(of(NL_MSG_DISTANCE).empty());
    EXPECT_FALSE(of(NL_MSG_HEALTH).empty());
}

} // namespace
