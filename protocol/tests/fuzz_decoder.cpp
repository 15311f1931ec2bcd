// libFuzzer harness of the C decoder (protocol/c/nanolink.c), with oracles.
//
// The fuzz input is a small program: "append a valid frame of message k with these payload
// bytes", "flip 1 to 3 bits of the last frame", "insert garbage", "drop or truncate", "repeat the
// last frame". The resulting stream is fed byte by byte to nl_decoder_feed, then 25 zero bytes (a
// candidate is decided within that many bytes of its STX). Oracles, any failure aborts:
//   1. no crash, no sanitizer report, the decoder never holds more than its buffer;
//   2. every delivered frame, rebuilt with an independent CRC, is byte-identical to a valid frame
//      that really is in the stream (a corrupted frame accepted as valid fails this);
//   3. delivered frames and every counter equal those of a reference decoder written here
//      independently as a plain left-to-right scan of the whole stream (with its own table CRC);
//   4. resynchronisation: every original frame left intact is delivered unless a frame delivered
//      before it overlaps it (or it repeats the frame just before it: a duplicate);
//   5. a frame mutated only by 1 to 3 bit flips is never delivered (Hamming distance 4).
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "nanolink.h"

namespace {

using Bytes = std::vector<uint8_t>;

[[noreturn]] void fail(const char *what, const Bytes &stream)
{
    std::fprintf(stderr, "fuzz oracle failed: %s\nstream:", what);
    for (uint8_t b : stream)
        std::fprintf(stderr, " %02x", b);
    std::fprintf(stderr, "\n");
    std::abort();
}

// Table CRC, written independently of nanolink.c's bitwise one.
struct RefCrc {
    uint16_t table[256];
    RefCrc()
    {
        for (int i = 0; i < 256; i++) {
            uint16_t c = static_cast<uint16_t>(i << 8);
            for (int k = 0; k < 8; k++)
                c = static_cast<uint16_t>((c & 0x8000) ? (c << 1) ^ 0x1021 : c << 1);
            table[i] = c;
        }
    }
    uint16_t run(const uint8_t *p, size_t n, uint16_t crc = 0xFFFF) const
    {
        while (n--)
            crc = static_cast<uint16_t>((crc << 8) ^ table[((crc >> 8) ^ *p++) & 0xFF]);
        return crc;
    }
};
const RefCrc ref_crc;

struct Info {
    bool known;
    uint8_t len, extra;
};
Info info(uint8_t msgid)
{
    Info i{false, 0, 0};
    i.known = nl_message_info(msgid, &i.len, &i.extra) != 0;
    return i;
}

struct Counters {
    unsigned frames_ok = 0, crc_errors = 0, bad_length = 0, unknown_msgid = 0, version_mismatch = 0,
             lost = 0, duplicates = 0, garbage_bytes = 0;
    bool operator==(const Counters &o) const
    {
        return std::memcmp(this, &o, sizeof o) == 0;
    }
};

struct Delivered {
    size_t pos;  // reference decoder only
    Bytes frame;
};

// The reference: a plain scan over the whole stream (SPEC.md "Receiver behaviour").
struct Reference {
    std::vector<Delivered> out;
    std::vector<Delivered> accepted;  // out plus the frames dropped as duplicates
    Counters c;
    size_t pending = 0;

    enum Verdict { NEED, REJECT, ACCEPT };

    Verdict judge(const Bytes &s, size_t p, size_t &frame_len)
    {
        size_t avail = s.size() - p;
        if (avail < 2)
            return NEED;
        uint8_t len = s[p + 1];
        if (len > NL_MAX_FRAME - 7) {
            c.bad_length++;
            return REJECT;
        }
        frame_len = len + 7u;
        if (avail < 3)
            return NEED;
        uint16_t received = 0;
        if (s[p + 2] != NL_PROTOCOL_VERSION) {
            c.version_mismatch++;
            return REJECT;
        }
        if (avail < 5)
            return NEED;
        Info i = info(s[p + 4]);
        if (!i.known) {
            c.unknown_msgid++;
            return REJECT;
        }
        // a downlink message may carry the signature block (SPEC.md 11)
        bool signed_len = nl_message_is_downlink(s[p + 4]) && len == i.len + NL_SIGNATURE_LEN;
        if (i.len != len && !signed_len) {
            c.bad_length++;
            return REJECT;
        }
        if (avail < frame_len)
            return NEED;
        received = static_cast<uint16_t>(s[p + frame_len - 2] | s[p + frame_len - 1] << 8);
        if (ref_crc.run(&i.extra, 1, ref_crc.run(&s[p + 1], len + 4u)) != received) {
            c.crc_errors++;
            return REJECT;
        }
        return ACCEPT;
    }

    void run(const Bytes &s)
    {
        bool have_last = false;
        uint8_t last_seq = 0;
        uint16_t last_crc = 0;
        size_t p = 0;
        while (p < s.size()) {
            if (s[p] != NL_STX) {
                c.garbage_bytes++;
                p++;
                continue;
            }
            size_t frame_len = 0;
            Verdict v = judge(s, p, frame_len);
            if (v == NEED) {
                pending = s.size() - p;
                return;
            }
            if (v == REJECT) {
                c.garbage_bytes++;
                p++;
                continue;
            }
            uint8_t seq = s[p + 3];
            uint16_t crc = static_cast<uint16_t>(s[p + frame_len - 2] | s[p + frame_len - 1] << 8);
            accepted.push_back({p, Bytes(s.begin() + static_cast<long>(p), s.begin() + static_cast<long>(p + frame_len))});
            if (have_last && seq == last_seq && crc == last_crc) {
                c.duplicates++;
            } else {
                if (have_last && s[p + 4] != NL_MSG_BOOT)
                    c.lost += static_cast<uint8_t>(seq - last_seq - 1);
                c.frames_ok++;
                out.push_back({p, Bytes(s.begin() + static_cast<long>(p), s.begin() + static_cast<long>(p + frame_len))});
            }
            have_last = true;
            last_seq = seq;
            last_crc = crc;
            p += frame_len;
        }
    }
};

struct Harness {
    Bytes stream;
    std::vector<Bytes> delivered;
    const Bytes *stream_for_errors = nullptr;

    static void on_frame(void *ctx, const nl_frame_t *f)
    {
        auto *h = static_cast<Harness *>(ctx);
        // Rebuild the frame from what the decoder reports, with the reference CRC: if the decoder
        // accepted a frame whose CRC was wrong, the rebuilt frame is not in the stream.
        Info i = info(f->msgid);
        bool signed_len = nl_message_is_downlink(f->msgid) && f->len == i.len + NL_SIGNATURE_LEN;
        if (!i.known || (i.len != f->len && !signed_len))
            fail("delivered a frame of an unknown id or wrong length", h->stream);
        if ((nl_frame_signature(f) != nullptr) != signed_len || f->frame + NL_HEADER_LEN != f->payload)
            fail("signature block or frame pointer inconsistent with the length", h->stream);
        Bytes frame = {NL_STX, f->len, NL_PROTOCOL_VERSION, f->seq, f->msgid};
        frame.insert(frame.end(), f->payload, f->payload + f->len);
        uint16_t crc = ref_crc.run(&i.extra, 1, ref_crc.run(frame.data() + 1, frame.size() - 1));
        frame.push_back(static_cast<uint8_t>(crc));
        frame.push_back(static_cast<uint8_t>(crc >> 8));
        h->delivered.push_back(frame);
    }
};

bool contains(const Bytes &hay, const Bytes &needle)
{
    if (needle.size() > hay.size())
        return false;
    for (size_t i = 0; i + needle.size() <= hay.size(); i++)
        if (std::memcmp(&hay[i], needle.data(), needle.size()) == 0)
            return true;
    return false;
}

struct Reader {
    const uint8_t *p;
    size_t n;
    bool empty() const { return n == 0; }
    uint8_t byte() { return n ? (n--, *p++) : 0; }
};

struct Original {
    size_t pos;
    Bytes frame;
    bool intact = true;      // its bytes are in the stream unchanged
    bool bit_flipped = false;  // mutated by 1..3 bit flips and nothing else
    Bytes flipped;
};

const uint8_t kIds[] = {NL_MSG_BOOT,   NL_MSG_DISTANCE, NL_MSG_TRIGGER,  NL_MSG_MODE,       NL_MSG_HEALTH,
                        NL_MSG_SAFETY, NL_MSG_ACK,      NL_MSG_NACK,     NL_MSG_CONFIG,     NL_MSG_SET_MODE,
                        NL_MSG_SET_CONFIG, NL_MSG_GET_CONFIG, NL_MSG_PING, NL_MSG_SET_KEY};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    Reader in{data, size};
    std::vector<Original> originals;
    Bytes stream;
    uint8_t seq = in.byte();

    while (!in.empty() && stream.size() < 2048) {
        uint8_t op = in.byte();
        switch (op % 8) {
        case 0: case 1: case 2: case 3: {  // a valid frame; SEQ mostly consecutive
            uint8_t msgid = kIds[in.byte() % sizeof kIds];
            Info i = info(msgid);
            if (nl_message_is_downlink(msgid) && (op & 0x40))  // signed: the block is payload bytes here
                i.len = static_cast<uint8_t>(i.len + NL_SIGNATURE_LEN);
            uint8_t frame[NL_MAX_FRAME];
            for (uint8_t k = 0; k < i.len; k++)
                frame[NL_HEADER_LEN + k] = in.byte();
            seq = static_cast<uint8_t>((op & 0x30) == 0x30 ? in.byte() : seq + 1);
            uint8_t n = nl_finish_frame(frame, seq, msgid, i.len, i.extra);
            originals.push_back({stream.size(), Bytes(frame, frame + n), true, false, Bytes()});
            stream.insert(stream.end(), frame, frame + n);
            break;
        }
        case 4: {  // flip 1..3 distinct bits of the last frame
            if (originals.empty() || !originals.back().intact || originals.back().pos + originals.back().frame.size() != stream.size())
                break;
            Original &o = originals.back();
            unsigned flips = 1 + in.byte() % 3;
            // Anywhere, or only in SEQ, payload and CRC: there the length and crc_extra stay those
            // of the original, so the CRC's Hamming distance of 4 guarantees the rejection
            // (flipping LEN or MSGID makes a candidate of other bytes, caught with p = 2^-16 only).
            bool anywhere = (op & 0x10) != 0;
            size_t first_bit = anywhere ? 8 : 8 * 5;
            size_t bits = o.frame.size() * 8 - first_bit;
            std::vector<size_t> chosen;
            for (unsigned k = 0; k < flips; k++) {
                size_t bit = (in.byte() | in.byte() << 8) % (bits + (anywhere ? 0 : 8));
                bit = anywhere ? first_bit + bit : (bit < 8 ? 24 + bit : first_bit + bit - 8);
                bool dup = false;
                for (size_t c : chosen)
                    dup = dup || c == bit;
                if (!dup)
                    chosen.push_back(bit);
            }
            for (size_t bit : chosen)
                stream[o.pos + bit / 8] ^= static_cast<uint8_t>(1u << (bit % 8));
            o.intact = false;
            o.bit_flipped = !anywhere;
            o.flipped = Bytes(stream.begin() + static_cast<long>(o.pos), stream.end());
            break;
        }
        case 5: {  // garbage, which may hold STX bytes and even whole valid frames
            unsigned k = in.byte() % 24;
            while (k--)
                stream.push_back(in.byte());
            break;
        }
        case 6: {  // drop one byte of the last frame, or cut it short
            if (originals.empty() || originals.back().pos + originals.back().frame.size() != stream.size())
                break;
            Original &o = originals.back();
            size_t at = o.pos + in.byte() % o.frame.size();
            if (op & 0x10)
                stream.resize(at);
            else
                stream.erase(stream.begin() + static_cast<long>(at));
            o.intact = false;
            o.bit_flipped = false;
            break;
        }
        case 7: {  // the radio repeats the last frame
            if (originals.empty() || !originals.back().intact || originals.back().pos + originals.back().frame.size() != stream.size())
                break;
            Original copy = originals.back();
            copy.pos = stream.size();
            stream.insert(stream.end(), copy.frame.begin(), copy.frame.end());
            originals.push_back(copy);
            break;
        }
        }
    }
    stream.insert(stream.end(), NL_LONGEST_PAYLOAD + NL_OVERHEAD, 0x00);  // decides every candidate

    Harness h;
    h.stream = stream;
    nl_decoder_t d;
    nl_decoder_init(&d);
    for (uint8_t b : stream) {
        nl_decoder_feed(&d, b, Harness::on_frame, &h);
        if (d.n > sizeof d.buf)
            fail("decoder buffer overflow", stream);
    }
    if (d.n != 0)
        fail("bytes still held after NL_LONGEST_PAYLOAD + NL_OVERHEAD padding bytes", stream);

    // Oracle 2: delivered frames are real, valid frames of the stream.
    for (const Bytes &f : h.delivered)
        if (!contains(stream, f))
            fail("delivered a frame that is not in the stream (a corrupted frame accepted)", stream);

    // Oracle 3: same result as the reference scan.
    Reference ref;
    ref.run(stream);
    Counters got;
    got.frames_ok = d.frames_ok;
    got.crc_errors = d.crc_errors;
    got.bad_length = d.bad_length;
    got.unknown_msgid = d.unknown_msgid;
    got.version_mismatch = d.version_mismatch;
    got.lost = d.lost;
    got.duplicates = d.duplicates;
    got.garbage_bytes = d.garbage_bytes;
    if (!(got == ref.c))
        fail("counters differ from the reference decoder", stream);
    if (ref.pending != 0)
        fail("reference holds bytes after padding", stream);
    if (h.delivered.size() != ref.out.size())
        fail("number of frames differs from the reference decoder", stream);
    for (size_t k = 0; k < ref.out.size(); k++)
        if (h.delivered[k] != ref.out[k].frame)
            fail("a frame differs from the reference decoder", stream);

    // Oracle 4: intact originals are found again after any corruption before them (delivered,
    // or dropped as a duplicate of the frame before), unless an accepted frame overlaps them.
    for (const Original &o : originals) {
        if (!o.intact)
            continue;
        bool overlapped = false, found = false;
        for (const Delivered &r : ref.accepted) {
            if (r.pos == o.pos && r.frame == o.frame)
                found = true;
            else if (r.pos < o.pos + o.frame.size() && o.pos < r.pos + r.frame.size())
                overlapped = true;
        }
        if (!found && !overlapped)
            fail("an intact frame was swallowed", stream);
    }

    // Oracle 5: frames with 1..3 flipped bits are never delivered.
    for (const Original &o : originals)
        if (o.bit_flipped)
            for (const Bytes &f : h.delivered)
                if (f == o.flipped)
                    fail("a frame with 1 to 3 flipped bits was accepted", stream);
    return 0;
}
