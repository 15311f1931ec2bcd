// libFuzzer harness of the signed-command check (src/sign.c behind protocol/c's decoder).
//
// The input is a small program over a set of frames signed with the key at start-up (links 1
// and 2, increasing timestamps): "append signed frame k" (any order, any number of times),
// "append it with 1..3 bits flipped and the CRC re-made" (so it reaches the mac check),
// "append it unsigned", "append it signed with another key", "garbage", "reset the Nano"
// (sign_init again over the same EEPROM). Oracles, any failure aborts:
//   1. no crash, no sanitizer report;
//   2. every frame sign_check accepts is byte-identical to one of the signed frames, never a
//      mutated or foreign-key one;
//   3. no signed frame is accepted twice, across resets too (the EEPROM high-water mark);
//   4. per link, accepted timestamps strictly increase;
//   5. each delivered downlink frame increments exactly one outcome counter (throttled included:
//      frames closer than NL_SIGN_CHECK_GAP_MS to the last mac check are refused unchecked).
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <set>
#include <vector>

extern "C" {
#include "nanolink.h"
#include "nv.h"
#include "sha256.h"
#include "sign.h"
}

using Bytes = std::vector<uint8_t>;

static uint8_t eeprom[1024];
extern "C" uint8_t nv_read(uint16_t addr) { return eeprom[addr % sizeof eeprom]; }
extern "C" void nv_update(uint16_t addr, uint8_t value) { eeprom[addr % sizeof eeprom] = value; }

namespace {

const uint8_t kKey[32] = {9, 8, 7, 6, 5, 4, 3, 2, 1, 0, 11, 12, 13, 14, 15, 16,
                          17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32};
const uint8_t kOtherKey[32] = {1};

[[noreturn]] void fail(const char *what)
{
    std::fprintf(stderr, "fuzz oracle failed: %s\n", what);
    std::abort();
}

Bytes make(uint8_t msgid, uint8_t seq, const Bytes &fields, bool sign, uint8_t link, uint64_t stamp, const uint8_t *key)
{
    uint8_t len, extra;
    nl_message_info(msgid, &len, &extra);
    uint8_t f[NL_MAX_FRAME] = {0};
    std::memcpy(f + NL_HEADER_LEN, fields.data(), len);
    uint8_t total = len;
    if (sign) {
        uint8_t *p = f + NL_HEADER_LEN + len;
        p[0] = link;
        for (int i = 0; i < 6; i++)
            p[1 + i] = static_cast<uint8_t>(stamp >> (8 * i));
        total = static_cast<uint8_t>(len + NL_SIGNATURE_LEN);
        f[1] = total;
        f[2] = NL_PROTOCOL_VERSION;
        f[3] = seq;
        f[4] = msgid;
        uint8_t mac[32];
        hmac_sha256(key, 32, f + 1, static_cast<uint16_t>(NL_HEADER_LEN - 1 + len + 7), mac);
        std::memcpy(p + 7, mac, 6);
    }
    uint8_t n = nl_finish_frame(f, seq, msgid, total, extra);
    return Bytes(f, f + n);
}

struct Signed {
    Bytes frame;
    uint8_t link;
    uint64_t stamp;
};
std::vector<Signed> g_signed;

void setup_once()
{
    if (!g_signed.empty())
        return;
    const uint8_t ids[] = {NL_MSG_SET_MODE, NL_MSG_PING, NL_MSG_GET_CONFIG, NL_MSG_SET_CONFIG};
    for (int i = 0; i < 12; i++) {
        uint8_t link = static_cast<uint8_t>(1 + i % 2);
        uint64_t stamp = 1000 + 37 * static_cast<uint64_t>(i) + (i % 3 == 0 ? 7000000 : 0); /* some jump the reserve */
        Bytes fields(16, static_cast<uint8_t>(i));
        fields[0] = 1 + i % 2;
        g_signed.push_back({make(ids[i % 4], static_cast<uint8_t>(i), fields, true, link, stamp, kKey), link, stamp});
    }
}

struct Run {
    sign_t s;
    std::set<size_t> accepted;
    std::map<uint8_t, uint64_t> last_stamp;
    unsigned delivered = 0, ok = 0;
    uint32_t now_ms = 0, step_ms = NL_SIGN_CHECK_GAP_MS; /* the op decides: spaced frames or a flood */

    static void on_frame(void *ctx, const nl_frame_t *f)
    {
        auto *r = static_cast<Run *>(ctx);
        if (!nl_message_is_downlink(f->msgid))
            return;
        r->delivered++;
        Bytes frame(f->frame, f->frame + f->len + NL_OVERHEAD);
        r->now_ms += r->step_ms;
        sign_result_t v = sign_check(&r->s, f, r->now_ms);
        if (v == SIGN_STORAGE)
            fail("storage failure with a working EEPROM");
        if (v != SIGN_OK)
            return;
        r->ok++;
        size_t k = 0;
        while (k < g_signed.size() && g_signed[k].frame != frame)
            k++;
        if (k == g_signed.size())
            fail("accepted a frame that is not one of the signed frames");
        if (!r->accepted.insert(k).second)
            fail("accepted the same signed frame twice");
        auto it = r->last_stamp.find(g_signed[k].link);
        if (it != r->last_stamp.end() && g_signed[k].stamp <= it->second)
            fail("accepted timestamps of a link do not increase");
        r->last_stamp[g_signed[k].link] = g_signed[k].stamp;
    }
    unsigned counted() const
    {
        return s.unsigned_frames + s.bad_signature + s.replayed + s.old + s.throttled;
    }
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    setup_once();
    std::memset(eeprom, 0xFF, sizeof eeprom);
    Run r;
    sign_init(&r.s, 0, 0);
    sign_set_key(&r.s, kKey);
    nl_decoder_t d;
    nl_decoder_init(&d);
    unsigned counted_before_resets = 0, ok_before = 0;
    size_t i = 0;
    auto byte = [&]() -> uint8_t { return i < size ? data[i++] : 0; };
    auto feed = [&](const Bytes &b) {
        for (uint8_t c : b)
            nl_decoder_feed(&d, c, Run::on_frame, &r);
    };
    while (i < size) {
        uint8_t op = byte();
        const Signed &sg = g_signed[byte() % g_signed.size()];
        r.step_ms = (op & 0x80) ? (op & 0x3F) : NL_SIGN_CHECK_GAP_MS;
        switch (op % 6) {
        case 0: case 1:
            feed(sg.frame);
            break;
        case 2: {  // bits flipped after STX..before CRC, CRC re-made: reaches the mac check
            Bytes f = sg.frame;
            unsigned flips = 1 + byte() % 3;
            for (unsigned k = 0; k < flips; k++) {
                size_t bit = 8 * NL_HEADER_LEN + byte() % (8 * (f.size() - NL_HEADER_LEN - NL_CRC_LEN));
                f[bit / 8] ^= static_cast<uint8_t>(1u << (bit % 8));
            }
            uint8_t len, extra;
            nl_message_info(f[4], &len, &extra);
            nl_finish_frame(f.data(), f[3], f[4], f[1], extra);
            feed(f);
            break;
        }
        case 3: {  // the same command unsigned, or signed with another key, same link and stamp
            Bytes fields(sg.frame.begin() + NL_HEADER_LEN, sg.frame.end() - NL_CRC_LEN - NL_SIGNATURE_LEN);
            fields.resize(16);
            feed(make(sg.frame[4], sg.frame[3], fields, (op & 0x10) != 0, sg.link, sg.stamp + (op >> 5), kOtherKey));
            break;
        }
        case 4: {  // garbage
            Bytes g(byte() % 16);
            for (auto &c : g)
                c = byte();
            feed(g);
            break;
        }
        case 5:  // the Nano resets: RAM state gone, EEPROM kept
            counted_before_resets += r.counted();
            ok_before += r.ok;
            r.ok = 0;
            r.last_stamp.clear();  /* the oracle on stamps is per boot; replays are caught by `accepted` */
            sign_init(&r.s, r.now_ms, 0);
            nl_decoder_init(&d);
            break;
        }
    }
    if (counted_before_resets + r.counted() + ok_before + r.ok != r.delivered)
        fail("a delivered downlink frame was not counted exactly once");
    return 0;
}
