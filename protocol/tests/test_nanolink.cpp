// GoogleTest of the C codec (protocol/c) on the golden vectors emitted by the Python encoder.
//
// frames.json: the C packer must produce the same bytes, and the C decoder must give back the
// fields. streams.json: fed byte by byte, the decoder must deliver exactly the expected messages
// and counters, and hold the expected number of bytes at the end.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstring>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "nanolink.h"
#include "nl_test_dispatch.hpp"

#ifndef NL_VECTORS_DIR
#error "build with -DNL_VECTORS_DIR=\"path/to/protocol/vectors\""
#endif

using nlohmann::json;

namespace {

json load(const std::string &name)
{
    std::ifstream in(std::string(NL_VECTORS_DIR) + "/" + name);
    if (!in)
        throw std::runtime_error("cannot open vectors file " + name + " in " NL_VECTORS_DIR);
    return json::parse(in);
}

std::vector<uint8_t> from_hex(const std::string &hex)
{
    std::vector<uint8_t> out;
    for (size_t i = 0; i + 1 < hex.size(); i += 2)
        out.push_back(static_cast<uint8_t>(std::stoul(hex.substr(i, 2), nullptr, 16)));
    return out;
}

std::string to_hex(const uint8_t *p, size_t n)
{
    std::string s;
    char b[3];
    for (size_t i = 0; i < n; i++) {
        std::snprintf(b, sizeof b, "%02x", p[i]);
        s += b;
    }
    return s;
}

struct Collected {
    std::vector<json> messages;
};

void collect(void *ctx, const nl_frame_t *f)
{
    auto *c = static_cast<Collected *>(ctx);
    std::string name;
    json fields = nltest::unpack_by_id(f->msgid, f->payload, name);
    c->messages.push_back({{"message", name}, {"seq", f->seq}, {"fields", fields}});
}

json stats_of(const nl_decoder_t &d)
{
    return {{"frames_ok", d.frames_ok},         {"crc_errors", d.crc_errors},
            {"bad_length", d.bad_length},       {"unknown_msgid", d.unknown_msgid},
            {"version_mismatch", d.version_mismatch}, {"lost", d.lost},
            {"duplicates", d.duplicates},       {"garbage_bytes", d.garbage_bytes}};
}

}  // namespace

TEST(Crc, CheckValueOfCcittFalse)
{
    // The catalogued check value of CRC-16/CCITT-FALSE over "123456789".
    const uint8_t text[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
    EXPECT_EQ(nl_crc16(text, sizeof text), 0x29B1);
}

TEST(Vectors, SameProtocolAsTheVectors)
{
    for (const char *file : {"frames.json", "streams.json", "signed.json"}) {
        json doc = load(file);
        EXPECT_EQ(doc.at("protocol_version").get<int>(), NL_PROTOCOL_VERSION) << file;
        EXPECT_EQ(doc.at("layout_hash").get<int>(), NL_LAYOUT_HASH) << file;
    }
}

TEST(Vectors, EveryMessageHasFrameVectors)
{
    json doc = load("frames.json");
    for (int id = 0; id < 256; id++) {
        uint8_t len, extra;
        if (!nl_message_info(static_cast<uint8_t>(id), &len, &extra))
            continue;
        bool found = false;
        for (const auto &v : doc.at("vectors"))
            found = found || v.at("msgid").get<int>() == id;
        EXPECT_TRUE(found) << "no frame vector for msgid " << id;
    }
}

TEST(Vectors, PackGivesTheVectorBytes)
{
    json doc = load("frames.json");
    ASSERT_FALSE(doc.at("vectors").empty());
    for (const auto &v : doc.at("vectors")) {
        uint8_t frame[NL_MAX_FRAME + 8];
        std::memset(frame, 0xEE, sizeof frame);
        uint8_t n = nltest::pack_by_name(v.at("message"), v.at("seq").get<uint8_t>(), v.at("fields"), frame);
        EXPECT_EQ(to_hex(frame, n), v.at("frame").get<std::string>()) << v.at("name");
        EXPECT_LE(n, NL_MAX_FRAME);
        EXPECT_EQ(frame[n], 0xEE) << v.at("name") << ": wrote past the frame";
    }
}

TEST(Vectors, DecodeGivesTheVectorFields)
{
    json doc = load("frames.json");
    for (const auto &v : doc.at("vectors")) {
        auto bytes = from_hex(v.at("frame"));
        nl_decoder_t d;
        nl_decoder_init(&d);
        Collected got;
        for (uint8_t b : bytes)
            nl_decoder_feed(&d, b, collect, &got);
        ASSERT_EQ(got.messages.size(), 1u) << v.at("name");
        EXPECT_EQ(got.messages[0].at("message"), v.at("message")) << v.at("name");
        EXPECT_EQ(got.messages[0].at("seq"), v.at("seq")) << v.at("name");
        EXPECT_EQ(got.messages[0].at("fields"), v.at("fields")) << v.at("name");
        EXPECT_EQ(d.frames_ok, 1) << v.at("name");
        EXPECT_EQ(nl_decoder_rejected(&d), 0) << v.at("name");
        EXPECT_EQ(d.n, 0) << v.at("name");
    }
}

TEST(Vectors, EveryFlippedBitOfEveryFrameIsRejected)
{
    // CRC-16/CCITT has Hamming distance 4 at these lengths: any 1 to 3 flipped bits are caught.
    json doc = load("frames.json");
    for (const auto &v : doc.at("vectors")) {
        auto bytes = from_hex(v.at("frame"));
        for (size_t bit = 8; bit < bytes.size() * 8; bit++) {  // the STX is not covered: skip it
            auto bad = bytes;
            bad[bit / 8] ^= static_cast<uint8_t>(1u << (bit % 8));
            nl_decoder_t d;
            nl_decoder_init(&d);
            Collected got;
            for (uint8_t b : bad)
                nl_decoder_feed(&d, b, collect, &got);
            EXPECT_TRUE(got.messages.empty()) << v.at("name") << " bit " << bit;
        }
    }
}

TEST(Vectors, StreamsGiveTheExpectedResult)
{
    json doc = load("streams.json");
    ASSERT_FALSE(doc.at("vectors").empty());
    for (const auto &v : doc.at("vectors")) {
        auto bytes = from_hex(v.at("stream"));
        nl_decoder_t d;
        nl_decoder_init(&d);
        Collected got;
        for (uint8_t b : bytes)
            nl_decoder_feed(&d, b, collect, &got);
        const json &expect = v.at("expect");
        EXPECT_EQ(json(got.messages), expect.at("messages")) << v.at("name");
        EXPECT_EQ(stats_of(d), expect.at("stats")) << v.at("name");
        EXPECT_EQ(d.n, expect.at("pending_bytes").get<int>()) << v.at("name");
        // peer_version is Python-only (it follows rejected frames of another version).
    }
}

struct SignedSeen {
    int frames = 0;
    std::string block;      /* link_id, timestamp, mac as hex */
    std::string covered;    /* the bytes the mac covers, as hex */
    json fields;
};

void collect_signed(void *ctx, const nl_frame_t *f)
{
    auto *c = static_cast<SignedSeen *>(ctx);
    c->frames++;
    const uint8_t *sig = nl_frame_signature(f);
    if (!sig)
        return;
    c->block = to_hex(sig, NL_SIGNATURE_LEN);
    c->covered = to_hex(f->frame + 1, static_cast<size_t>(sig + NL_SIGN_LINK_ID_LEN + NL_SIGN_STAMP_LEN - f->frame - 1));
    std::string name;
    c->fields = nltest::unpack_by_id(f->msgid, f->payload, name);
}

TEST(Vectors, SignedFramesDecodeWithTheirSignatureBlock)
{
    json doc = load("signed.json");
    ASSERT_FALSE(doc.at("vectors").empty());
    for (const auto &v : doc.at("vectors")) {
        auto bytes = from_hex(v.at("frame"));
        nl_decoder_t d;
        nl_decoder_init(&d);
        SignedSeen got;
        for (uint8_t b : bytes)
            nl_decoder_feed(&d, b, collect_signed, &got);
        ASSERT_EQ(got.frames, 1) << v.at("name");
        uint64_t stamp = v.at("timestamp").get<uint64_t>();
        std::string expect_block = to_hex(std::vector<uint8_t>{v.at("link_id").get<uint8_t>()}.data(), 1);
        for (int i = 0; i < 6; i++) {
            uint8_t b = static_cast<uint8_t>(stamp >> (8 * i));
            expect_block += to_hex(&b, 1);
        }
        expect_block += v.at("mac").get<std::string>();
        EXPECT_EQ(got.block, expect_block) << v.at("name");
        EXPECT_EQ(got.covered, v.at("signed_bytes").get<std::string>()) << v.at("name");
        EXPECT_EQ(got.fields, v.at("fields")) << v.at("name");
    }
}

TEST(Decoder, UnsignedDownlinkHasNoSignatureBlock)
{
    uint8_t frame[NL_MAX_FRAME];
    nl_ping_t ping = {0};
    uint8_t n = nl_pack_ping(frame, 4, &ping);
    nl_decoder_t d;
    nl_decoder_init(&d);
    SignedSeen got;
    for (uint8_t i = 0; i < n; i++)
        nl_decoder_feed(&d, frame[i], collect_signed, &got);
    EXPECT_EQ(got.frames, 1);
    EXPECT_TRUE(got.block.empty());
}

TEST(Decoder, NullHandlerStillCounts)
{
    nl_trigger_t t = {1000, 1, 150, 149};
    uint8_t frame[NL_MAX_FRAME];
    uint8_t n = nl_pack_trigger(frame, 3, &t);
    nl_decoder_t d;
    nl_decoder_init(&d);
    for (uint8_t i = 0; i < n; i++)
        nl_decoder_feed(&d, frame[i], nullptr, nullptr);
    EXPECT_EQ(d.frames_ok, 1);
}

TEST(Decoder, DuplicatesDroppedUnlessKept)
{
    nl_trigger_t t = {1000, 1, 150, 149};
    uint8_t frame[NL_MAX_FRAME];
    uint8_t n = nl_pack_trigger(frame, 3, &t);
    for (uint8_t keep = 0; keep < 2; keep++) {
        nl_decoder_t d;
        nl_decoder_init(&d);
        d.keep_duplicates = keep;
        Collected got;
        for (int copy = 0; copy < 3; copy++)
            for (uint8_t i = 0; i < n; i++)
                nl_decoder_feed(&d, frame[i], collect, &got);
        EXPECT_EQ(d.duplicates, 2);
        EXPECT_EQ(d.lost, 0) << "a copy is no SEQ gap";
        EXPECT_EQ(got.messages.size(), keep ? 3u : 1u);
        EXPECT_EQ(d.frames_ok, keep ? 3 : 1);
    }
}

TEST(Decoder, LongRandomStreamOfFramesAndNoise)
{
    // A host-side randomised run (the libFuzzer run is the deeper one): frames separated by noise
    // without STX are all delivered, in order.
    std::mt19937 rng(12345);
    std::vector<uint8_t> stream;
    std::vector<std::string> sent;
    for (int i = 0; i < 2000; i++) {
        nl_distance_t m = {static_cast<uint32_t>(rng()), static_cast<uint16_t>(rng() % 4001),
                           static_cast<uint16_t>(rng() % 4001), static_cast<uint8_t>(rng()),
                           static_cast<uint8_t>(rng() % 16)};
        uint8_t frame[NL_MAX_FRAME];
        uint8_t n = nl_pack_distance(frame, static_cast<uint8_t>(i), &m);
        sent.push_back(to_hex(frame + NL_HEADER_LEN, NL_DISTANCE_LEN));
        stream.insert(stream.end(), frame, frame + n);
        for (unsigned k = rng() % 5; k; k--) {
            uint8_t noise = static_cast<uint8_t>(rng());
            stream.push_back(noise == NL_STX ? 0 : noise);
        }
    }
    struct Payloads {
        std::vector<std::string> got;
    } payloads;
    nl_decoder_t d;
    nl_decoder_init(&d);
    for (uint8_t b : stream)
        nl_decoder_feed(&d, b, [](void *ctx, const nl_frame_t *f) {
            static_cast<Payloads *>(ctx)->got.push_back(to_hex(f->payload, f->len));
        }, &payloads);
    EXPECT_EQ(payloads.got, sent);
    EXPECT_EQ(d.lost, 0);
}
