/* test_sign.cpp - SHA-256 (FIPS 180-2 examples), HMAC-SHA256 (RFC 4231), the protocol's signed
 * golden vectors, and the signed-command check of the whole app: refusals counted in HEALTH and
 * never answered, the EEPROM high-water mark across resets, the pairing window. */
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "fakes.h"

extern "C" {
#include "app.h"
#include "config.h"
#include "nv.h"
}

#ifndef NL_VECTORS_DIR
#error "build with -DNL_VECTORS_DIR=\"path/to/protocol/vectors\""
#endif

namespace {

std::vector<uint8_t> bytes(const std::string &s)
{
    return std::vector<uint8_t>(s.begin(), s.end());
}

std::vector<uint8_t> from_hex(const std::string &hex)
{
    std::vector<uint8_t> out;
    for (size_t i = 0; i + 1 < hex.size(); i += 2)
        out.push_back(static_cast<uint8_t>(std::stoul(hex.substr(i, 2), nullptr, 16)));
    return out;
}

std::string hex(const uint8_t *p, size_t n)
{
    static const char *d = "0123456789abcdef";
    std::string s;
    for (size_t i = 0; i < n; i++) {
        s += d[p[i] >> 4];
        s += d[p[i] & 15];
    }
    return s;
}

std::string sha(const std::vector<uint8_t> &m)
{
    sha256_t s;
    uint8_t out[32];
    sha256_init(&s);
    sha256_update(&s, m.data(), static_cast<uint16_t>(m.size()));
    sha256_final(&s, out);
    return hex(out, 32);
}

std::string mac(const std::vector<uint8_t> &key, const std::vector<uint8_t> &msg)
{
    uint8_t out[32];
    hmac_sha256(key.data(), static_cast<uint16_t>(key.size()), msg.data(), static_cast<uint16_t>(msg.size()), out);
    return hex(out, 32);
}

/* FIPS 180-2, appendix B (and the empty message). */
TEST(Sha256, Fips180Examples)
{
    EXPECT_EQ(sha(bytes("abc")), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    EXPECT_EQ(sha(bytes("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq")),
              "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
    EXPECT_EQ(sha({}), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
    sha256_t s;
    uint8_t out[32];
    std::vector<uint8_t> a(1000, 'a');
    sha256_init(&s);
    for (int i = 0; i < 1000; i++)
        sha256_update(&s, a.data(), 1000);
    sha256_final(&s, out);
    EXPECT_EQ(hex(out, 32), "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}

TEST(Sha256, PaddingEdgesAndByteByByteFeeding)
{
    /* 55, 56, 63, 64 bytes: the length field just fits, just does not, a full block */
    const char *want[] = {"9f4390f8d30c2dd92ec9f095b65e2b9ae9b0a925a5258e241c9f1e910f734318",
                          "b35439a4ac6f0948b6d6f9e3c6af0f5f590ce20f1bde7090ef7970686ec6738a",
                          "7d3e74a05d7db15bce4ad9ec0658ea98e3f06eeecf16b4c6fff2da457ddc2f34",
                          "ffe054fe7ae0cb6dc65c3af9b61d5209f439851db43d0ba5997337df154668eb"};
    size_t lens[] = {55, 56, 63, 64};
    for (int k = 0; k < 4; k++) {
        std::vector<uint8_t> m(lens[k], 'a');
        EXPECT_EQ(sha(m), want[k]) << lens[k];
        sha256_t s;
        uint8_t out[32];
        sha256_init(&s);
        for (uint8_t b : m)
            sha256_update(&s, &b, 1);
        sha256_final(&s, out);
        EXPECT_EQ(hex(out, 32), want[k]) << lens[k] << " byte by byte";
    }
}

/* RFC 4231, test cases 1 to 7 (case 5 is truncated to 128 bits). */
TEST(HmacSha256, Rfc4231)
{
    EXPECT_EQ(mac(std::vector<uint8_t>(20, 0x0b), bytes("Hi There")),
              "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7");
    EXPECT_EQ(mac(bytes("Jefe"), bytes("what do ya want for nothing?")),
              "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
    EXPECT_EQ(mac(std::vector<uint8_t>(20, 0xaa), std::vector<uint8_t>(50, 0xdd)),
              "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe");
    std::vector<uint8_t> k4;
    for (int i = 1; i <= 25; i++)
        k4.push_back(static_cast<uint8_t>(i));
    EXPECT_EQ(mac(k4, std::vector<uint8_t>(50, 0xcd)),
              "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b");
    EXPECT_EQ(mac(std::vector<uint8_t>(20, 0x0c), bytes("Test With Truncation")).substr(0, 32),
              "a3b6167473100ee06e0c796c2955552b");
    EXPECT_EQ(mac(std::vector<uint8_t>(131, 0xaa), bytes("Test Using Larger Than Block-Size Key - Hash Key First")),
              "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54");
    EXPECT_EQ(mac(std::vector<uint8_t>(131, 0xaa),
                  bytes("This is a test using a larger than block-size key and a larger than block-size data. The key "
                        "needs to be hashed before being used by the HMAC algorithm.")),
              "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2");
}

/* The macs the Python encoder put into protocol/vectors/signed.json. */
TEST(HmacSha256, ProtocolSignedVectors)
{
    std::ifstream in(std::string(NL_VECTORS_DIR) + "/signed.json");
    ASSERT_TRUE(in) << "protocol/vectors/signed.json";
    nlohmann::json doc = nlohmann::json::parse(in);
    auto key = from_hex(doc.at("key"));
    ASSERT_EQ(key.size(), (size_t)NL_KEY_BYTES);
    ASSERT_FALSE(doc.at("vectors").empty());
    for (const auto &v : doc.at("vectors")) {
        EXPECT_EQ(mac(key, from_hex(v.at("signed_bytes"))).substr(0, 12), v.at("mac").get<std::string>())
            << v.at("name");
        /* and the frame passes sign_check with that key */
        fakes_reset();
        fake_provision_key(key.data());
        sign_t s;
        sign_init(&s, 0, 0);
        auto frame = from_hex(v.at("frame"));
        nl_frame_t f{frame[4], frame[3], frame[1], frame.data() + NL_HEADER_LEN, frame.data()};
        uint64_t stamp = v.at("timestamp").get<uint64_t>();
        EXPECT_EQ(sign_check(&s, &f, 0), stamp == 0 ? SIGN_OLD : SIGN_OK) << v.at("name");
        frame[6] ^= 0x10; /* a field or the signature block changed (CRC not re-made: not the point here) */
        const uint32_t t = NL_SIGN_CHECK_GAP_MS;
        EXPECT_EQ(sign_check(&s, &f, t), SIGN_BAD_SIGNATURE) << v.at("name");
        EXPECT_EQ(sign_check(&s, &f, 2 * t - 1), SIGN_THROTTLED) << v.at("name")
            << ": no mac check within 100 ms of a refusal";
        EXPECT_EQ(sign_check(&s, &f, 2 * t), SIGN_BAD_SIGNATURE) << v.at("name");
    }
}

/* ---- the app ------------------------------------------------------------ */

struct SignTest : ::testing::Test {
    app_t a;
    UartReader rx;
    std::vector<Frame> frames;

    void SetUp() override
    {
        fakes_reset();
        fake_lidar.measure_ms = 5;
        fake_lidar.busy_polls = 0;
        fake_lidar.distance = [](uint32_t) { return 250; };
        fake_now_ms = 1000;
    }
    void boot(uint8_t jumper = 0)
    {
        app_init(&a, fake_now_ms, NL_RESET_CAUSE_POWER_ON, jumper);
        collect();
    }
    void collect()
    {
        for (auto &f : rx.take())
            frames.push_back(f);
    }
    void run(uint32_t ms)
    {
        for (uint32_t i = 0; i < ms; i++) {
            app_step(&a, fake_now_ms);
            collect();
            fake_now_ms++;
        }
    }
    /* Answers (ACK / NACK) since frame index from. */
    std::vector<Frame> answers(size_t from) const
    {
        std::vector<Frame> out;
        for (size_t i = from; i < frames.size(); i++)
            if (frames[i].msgid == NL_MSG_ACK || frames[i].msgid == NL_MSG_NACK)
                out.push_back(frames[i]);
        return out;
    }
    nl_health_t health()
    {
        run(1001);
        nl_health_t h{};
        for (auto &f : frames)
            if (f.msgid == NL_MSG_HEALTH)
                nl_unpack_health(f.payload.data(), &h);
        return h;
    }
    /* Send and return the answers it got. */
    std::vector<Frame> send(const std::vector<uint8_t> &frame)
    {
        size_t from = frames.size();
        uart_inject(frame);
        run(NL_SIGN_CHECK_GAP_MS);
        return answers(from);
    }
};

TEST_F(SignTest, SignedCommandsAreCarriedOut)
{
    boot();
    auto got = send(frame_set_mode(1, NL_OP_MODE_PASSIVE));
    ASSERT_EQ(got.size(), 1u);
    EXPECT_EQ(got[0].msgid, NL_MSG_ACK);
    EXPECT_EQ(a.mode.mode, NL_OP_MODE_PASSIVE);
    nl_health_t h = health();
    EXPECT_EQ(h.key_state, NL_KEY_STATE_SET);
    EXPECT_EQ(h.rx_unsigned + h.rx_bad_signature + h.rx_replayed + h.rx_old, 0);
    EXPECT_EQ(h.stamp_floor_lo, (uint32_t)fake_stamp);
}

TEST_F(SignTest, EveryRefusalIsSilentCountedAndChangesNothing)
{
    boot();
    ASSERT_EQ(send(frame_ping(1)).size(), 1u);
    auto good = frame_set_mode(2, NL_OP_MODE_PASSIVE);
    std::vector<uint8_t> other_key(32, 0x42);

    EXPECT_TRUE(send(unsigned_set_mode(3, NL_OP_MODE_PASSIVE)).empty());                       /* unsigned */
    EXPECT_TRUE(send(sign_frame(unsigned_set_mode(4, NL_OP_MODE_PASSIVE), 1, 0, other_key.data())).empty()); /* key */
    auto tampered = sign_frame(unsigned_set_mode(5, NL_OP_MODE_ACTIVE));
    {   /* change the mode byte and re-make the CRC: the mac no longer fits */
        tampered[5] = NL_OP_MODE_PASSIVE;
        nl_finish_frame(tampered.data(), tampered[3], NL_MSG_SET_MODE, tampered[1], NL_SET_MODE_CRC_EXTRA);
    }
    EXPECT_TRUE(send(tampered).empty());
    EXPECT_EQ(a.mode.mode, NL_OP_MODE_ACTIVE);

    ASSERT_EQ(send(good).size(), 1u); /* accepted once */
    EXPECT_EQ(a.mode.mode, NL_OP_MODE_PASSIVE);
    ASSERT_EQ(send(frame_set_mode(6, NL_OP_MODE_ACTIVE)).size(), 1u);
    EXPECT_TRUE(send(good).empty()); /* the same frame again: old (an older timestamp of link 1) */
    auto replay = sign_frame(unsigned_set_mode(7, NL_OP_MODE_PASSIVE), 1, fake_stamp); /* same stamp, new content */
    EXPECT_TRUE(send(replay).empty());
    auto old = sign_frame(unsigned_set_mode(8, NL_OP_MODE_PASSIVE), 1, 5);
    EXPECT_TRUE(send(old).empty());
    /* a new link id must sign above every accepted timestamp */
    EXPECT_TRUE(send(sign_frame(unsigned_set_mode(9, NL_OP_MODE_PASSIVE), 9, fake_stamp - 1)).empty());
    EXPECT_EQ(a.mode.mode, NL_OP_MODE_ACTIVE) << "a refused command was obeyed";

    nl_health_t h = health();
    EXPECT_EQ(h.rx_unsigned, 1);
    EXPECT_EQ(h.rx_bad_signature, 2);
    EXPECT_EQ(h.rx_replayed, 1);
    EXPECT_EQ(h.rx_old, 3);
    /* and the link still works */
    ASSERT_EQ(send(frame_ping(10)).size(), 1u);
    ASSERT_EQ(send(sign_frame(unsigned_ping(11), 9)).size(), 1u) << "a new link id above the floor";
}

TEST_F(SignTest, NoKeyRefusesEverything)
{
    std::memset(fake_nv, 0xFF, sizeof fake_nv);
    boot();
    EXPECT_TRUE(send(frame_ping(1)).empty());
    EXPECT_TRUE(send(unsigned_ping(2)).empty());
    EXPECT_TRUE(send(unsigned_set_key(3, fake_key)).empty()) << "no window: an unsigned SET_KEY is refused";
    nl_health_t h = health();
    EXPECT_EQ(h.key_state, NL_KEY_STATE_NONE);
    EXPECT_EQ(h.rx_bad_signature, 1);
    EXPECT_EQ(h.rx_unsigned, 2);
}

TEST_F(SignTest, AFloodIsThrottledAndTheLoopGoesOn)
{
    boot();
    run(200);
    /* back-to-back signed-looking frames with the wrong key: one mac check per 100 ms, the rest
     * refused unchecked (the real Nano would spend 24 ms on each check) */
    std::vector<uint8_t> other(32, 0x42);
    for (int i = 0; i < 50; i++)
        uart_inject(sign_frame(unsigned_set_mode((uint8_t)i, NL_OP_MODE_PASSIVE), 1, 0, other.data()));
    run(300);
    nl_health_t h = health();
    EXPECT_EQ(h.rx_bad_signature + h.rx_throttled, 50);
    EXPECT_LE(h.rx_bad_signature, 4);
    EXPECT_EQ(a.mode.mode, NL_OP_MODE_ACTIVE);
    EXPECT_EQ(send(frame_ping(60)).size(), 1u) << "after the flood, a real command goes through";
}

TEST_F(SignTest, CommandsBackToBackAreNotThrottled)
{
    boot();
    uart_inject(frame_ping(1));
    uart_inject(frame_set_mode(2, NL_OP_MODE_PASSIVE));
    uart_inject(frame_get_config(3));
    run(20);
    EXPECT_EQ(answers(0).size(), 3u);
    EXPECT_EQ(a.mode.mode, NL_OP_MODE_PASSIVE);
}

/* The whole-flight stranger test (hil_tests/tests/test_stranger_closedloop.py) sent 14 replays and
 * HEALTH counted 10: the four that came right after the same replay were dropped by the decoder as
 * radio duplicates (same SEQ and CRC as the frame before), refused without a count. Each copy is
 * now refused under the counter its content earns. */
TEST_F(SignTest, ACopyOfTheFrameJustBeforeIsCountedLikeAnyOther)
{
    boot();
    auto good = frame_set_mode(1, NL_OP_MODE_PASSIVE);
    ASSERT_EQ(send(good).size(), 1u);
    EXPECT_TRUE(send(good).empty()) << "a replay right after the command itself";
    EXPECT_TRUE(send(good).empty()) << "the same replay again";
    auto uns = unsigned_set_mode(2, NL_OP_MODE_ACTIVE);
    EXPECT_TRUE(send(uns).empty());
    EXPECT_TRUE(send(uns).empty());
    std::vector<uint8_t> other(32, 0x42);
    auto bad = sign_frame(unsigned_set_mode(3, NL_OP_MODE_ACTIVE), 1, 0, other.data());
    EXPECT_TRUE(send(bad).empty());
    uart_inject(bad);
    uart_inject(bad); /* at once: inside the gap the check of the copy before opened */
    run(NL_SIGN_CHECK_GAP_MS);
    EXPECT_EQ(a.mode.mode, NL_OP_MODE_PASSIVE) << "a copy was obeyed";
    nl_health_t h = health();
    EXPECT_EQ(h.rx_replayed, 2);
    EXPECT_EQ(h.rx_unsigned, 2);
    EXPECT_EQ(h.rx_bad_signature, 2);
    EXPECT_EQ(h.rx_throttled, 1);
    EXPECT_EQ(h.rx_rejected, 0);
    EXPECT_EQ(answers(0).size(), 1u) << "only the command itself answered";
}

TEST_F(SignTest, GarbageBytesReachHealth)
{
    boot();
    uart_inject({0x01, 0x02, 0x03, 0x04, 0x05});
    fake_uart_rx_lost = 7; /* bytes the receive interrupt could not keep (uart_avr.c) */
    nl_health_t h = health();
    EXPECT_EQ(h.rx_garbage, 5 + 7);
}

TEST_F(SignTest, HighWaterMarkSurvivesAResetAndIsWrittenRarely)
{
    boot();
    auto before_reset = frame_set_mode(1, NL_OP_MODE_PASSIVE);
    ASSERT_EQ(send(before_reset).size(), 1u);
    int writes = fake_nv_writes;
    EXPECT_GT(writes, 0) << "the first accepted timestamp reserves a mark";
    /* 200 commands 0.1 s apart in ground-station time: 20 s, under the 60 s reserve */
    uint64_t t = fake_stamp;
    for (int i = 0; i < 200; i++) {
        t += 10000;
        auto f = sign_frame(unsigned_ping((uint8_t)i), 1, t);
        ASSERT_EQ(send(f).size(), 1u) << i;
    }
    EXPECT_EQ(fake_nv_writes, writes) << "the mark is written at most once per reserve";
    /* a jump of more than the reserve writes one new mark (8 bytes at most) */
    t += 2 * SIGN_RESERVE_TICKS;
    ASSERT_EQ(send(sign_frame(unsigned_ping(1), 1, t)).size(), 1u);
    EXPECT_GT(fake_nv_writes, writes);
    EXPECT_LE(fake_nv_writes - writes, 8);

    /* reset: the frame recorded before it is refused, fresh ones pass */
    fake_now_ms += 10;
    frames.clear();
    boot();
    EXPECT_TRUE(send(before_reset).empty());
    nl_health_t h = health();
    EXPECT_EQ(h.rx_old, 1);
    uint64_t floor = h.stamp_floor_lo | (uint64_t)h.stamp_floor_hi << 32;
    EXPECT_EQ(floor, t + SIGN_RESERVE_TICKS) << "the floor starts at the reserved mark";
    EXPECT_TRUE(send(sign_frame(unsigned_ping(2), 1, floor)).empty());
    EXPECT_EQ(send(sign_frame(unsigned_ping(3), 1, floor + 1)).size(), 1u);
}

TEST_F(SignTest, TornMarkWriteKeepsThePreviousMark)
{
    boot();
    ASSERT_EQ(send(frame_ping(1)).size(), 1u);
    ASSERT_EQ(send(sign_frame(unsigned_ping(2), 1, fake_stamp + 2 * SIGN_RESERVE_TICKS)).size(), 1u);
    /* corrupt the slot just written: the other slot still holds a mark above the first ping */
    uint16_t slot = a.sign.mark_slot;
    fake_nv[SIGN_MARK_ADDR + slot * SIGN_MARK_SLOT + 2] ^= 0xFF;
    uint64_t first = fake_stamp;
    boot();
    EXPECT_TRUE(send(sign_frame(unsigned_ping(3), 1, first)).empty());
}

TEST_F(SignTest, PairingOnlyWithTheJumperAndOnlyInTheWindow)
{
    std::vector<uint8_t> key2(32);
    for (int i = 0; i < 32; i++)
        key2[i] = (uint8_t)(0xA0 + i);
    boot(0);
    auto got = send(sign_frame(unsigned_set_key(1, key2.data())));
    ASSERT_EQ(got.size(), 1u);
    EXPECT_EQ(got[0].msgid, NL_MSG_NACK) << "no jumper: even a signed SET_KEY is refused";
    EXPECT_EQ(got[0].payload[6], NL_NACK_REASON_BAD_STATE);
    EXPECT_TRUE(send(unsigned_set_key(2, key2.data())).empty()) << "unsigned, no jumper: refused silently";

    boot(1);
    EXPECT_EQ(health().key_state, NL_KEY_STATE_PAIRING);
    got = send(unsigned_set_key(3, key2.data()));
    ASSERT_EQ(got.size(), 1u);
    EXPECT_EQ(got[0].msgid, NL_MSG_ACK);
    EXPECT_EQ(health().key_state, NL_KEY_STATE_SET) << "one SET_KEY closes the window";
    EXPECT_TRUE(send(frame_ping(4)).empty()) << "the old key no longer works";
    EXPECT_EQ(send(sign_frame(unsigned_ping(5), 1, 1, key2.data())).size(), 1u) << "the new key, mark reset to 0";
    got = send(unsigned_set_key(6, fake_key));
    EXPECT_TRUE(got.empty()) << "window closed";

    /* the window also closes by time */
    boot(1);
    run(SIGN_PAIRING_WINDOW_MS);
    got = send(unsigned_set_key(7, fake_key));
    EXPECT_TRUE(got.empty());
    EXPECT_EQ(send(sign_frame(unsigned_ping(8), 1, 3 * SIGN_RESERVE_TICKS, key2.data())).size(), 1u)
        << "key2 still in force";
}

}  // namespace
