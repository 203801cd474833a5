#include "protocol/p3.hpp"

#include <catch2/catch.hpp>
#include <set>
#include <string>
#include <vector>

#include "support/schema_check.hpp"

namespace p3 = rinknav::protocol::p3;
using rinknav::protocol::errc;

namespace {

std::vector<std::uint8_t> from_hex(std::string_view hex) {
  std::vector<std::uint8_t> out;
  auto nib = [](char c) { return c <= '9' ? c - '0' : (c | 0x20) - 'a' + 10; };
  for (std::size_t i = 0; i + 1 < hex.size(); i += 2) {
    if (hex[i] == ' ' || hex[i] == '\r') {
      --i;
      continue;
    }
    out.push_back(static_cast<std::uint8_t>(nib(hex[i]) << 4 | nib(hex[i + 1])));
  }
  return out;
}

std::span<const std::uint8_t> bytes_of(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

/// Everything a stream produced: decoded records and rejection reasons, in order.
struct stream_result {
  std::vector<p3::record> records;
  std::vector<errc> rejected;
};

/// Feeds `wire` in chunks of the given sizes (cycled) and collects the outcome.
stream_result feed(std::span<const std::uint8_t> wire, std::size_t first_chunk, std::size_t chunk = 0) {
  stream_result r;
  p3::stream_splitter sp;
  std::size_t pos = 0;
  bool first = true;
  while (pos < wire.size()) {
    std::size_t n = first ? first_chunk : (chunk ? chunk : wire.size());
    first = false;
    n = std::min(n, wire.size() - pos);
    auto piece = wire.subspan(pos, n);
    pos += n;
    while (!piece.empty()) {
      errc st;
      auto used = sp.put(piece, st);
      piece = piece.subspan(used);
      if (st == errc::need_more) break;
      if (st != errc::ok) {
        r.rejected.push_back(st);
        continue;
      }
      p3::record rec;
      const errc e = p3::decode(sp.record(), rec);
      if (e == errc::ok)
        r.records.push_back(std::move(rec));
      else
        r.rejected.push_back(e);
    }
  }
  return r;
}

std::vector<std::uint8_t> hex_lines_to_stream(const std::string& text) {
  std::vector<std::uint8_t> out;
  std::size_t start = 0;
  while (start < text.size()) {
    auto nl = text.find('\n', start);
    auto line = std::string_view(text).substr(start, nl == std::string::npos ? std::string::npos : nl - start);
    auto b = from_hex(line);
    out.insert(out.end(), b.begin(), b.end());
    start = nl == std::string::npos ? text.size() : nl + 1;
  }
  return out;
}

const std::string data_dir = RINKNAV_TEST_DATA;

}  // namespace

TEST_CASE("P3 CRC matches the AMB algorithm, not CCITT-FALSE", "[protocol][p3]") {
  const std::string check = "123456789";
  CHECK(p3::crc16(bytes_of(check)) == 0xA69D);
  // The vector: a real ProChip STATUS frame, CRC stored little-endian as 6c b1.
  auto frame = from_hex("8e021f006cb10000020001023500070210000601010a01008104d0000c008f");
  CHECK(p3::record_crc(frame) == 0xB16C);
  // ambp3client's GET_TIME request (version 0, length 0) carries CRC 0xEB5B.
  auto req = from_hex("8E0000005BEB000024000100040005008F");
  CHECK(p3::record_crc(req) == 0xEB5B);
}

TEST_CASE("P3 decodes a real STATUS frame by tag", "[protocol][p3]") {
  auto frame = from_hex("8e021f006cb10000020001023500070210000601010a01008104d0000c008f");
  auto r = feed(frame, frame.size());
  REQUIRE(r.rejected.empty());
  REQUIRE(r.records.size() == 1);
  const auto& rec = r.records[0];
  CHECK(rec.version == 2);
  CHECK(rec.tor == 0x0002);
  CHECK(rec.decoder_id == 0x000C00D0u);
  const auto& s = std::get<p3::status>(rec.body);
  CHECK(s.noise == 0x35);
  CHECK(s.temperature == 0x10);
  CHECK(s.gps == 1);
  CHECK(s.satellites == 0);
}

TEST_CASE("P3 host requests: GET_TIME v0 request decodes as a request", "[protocol][p3]") {
  auto req = from_hex("8E0000005BEB000024000100040005008F");
  p3::record rec;
  REQUIRE(p3::decode(req, rec) == errc::ok);
  CHECK(std::get<p3::get_time>(rec.body).is_request());
}

TEST_CASE("P3 ambp3client capture: every frame, every split", "[protocol][p3][capture]") {
  // vmindru/ambp3client test_server/amb.out (Apache-2.0): 1388 frames, 1304 STATUS + 84 PASSING.
  auto wire = hex_lines_to_stream(rinknav::test::read_file(data_dir + "/ambp3client/amb.out"));
  REQUIRE(wire.size() > 40000);
  auto whole = feed(wire, wire.size());
  CHECK(whole.rejected.empty());
  REQUIRE(whole.records.size() == 1388);
  std::size_t passings = 0, statuses = 0;
  std::set<std::uint32_t> transponders;
  for (const auto& rec : whole.records) {
    CHECK(rec.decoder_id == 0x00041813u);
    if (auto* p = std::get_if<p3::passing>(&rec.body)) {
      ++passings;
      transponders.insert(p->transponder.value());
      CHECK(p->rtc_time_us.value() > 1551500000000000ull);  // 2019-03-02
      CHECK(p->passing_number.has_value());
    }
    if (std::holds_alternative<p3::status>(rec.body)) ++statuses;
  }
  CHECK(passings == 84);
  CHECK(statuses == 1304);
  CHECK(transponders.size() == 3);

  // Split at every offset of the first 30 frames (plus a byte-at-a-time run over all): the
  // same records come out.
  std::vector<std::uint8_t> head(wire.begin(), wire.begin() + 30 * 40);
  auto reference = feed(head, head.size());
  for (std::size_t split = 1; split < head.size(); ++split) {
    auto r = feed(head, split);
    REQUIRE(r.records.size() == reference.records.size());
    REQUIRE(r.rejected.size() == reference.rejected.size());
  }
  auto bytewise = feed(wire, 1, 1);
  CHECK(bytewise.records.size() == 1388);
  CHECK(bytewise.rejected.empty());
}

TEST_CASE("P3 hama-jp session: unlock first, anonymised passings fail CRC", "[protocol][p3][capture]") {
  // hama-jp/AMB_RC_Lap_Timer session-2026-05-05.bin (Apache-2.0): 58 frames, the 15 PASSING
  // frames were anonymised without recomputing CRC (documented by its author).
  const auto raw = rinknav::test::read_file(data_dir + "/AMB_RC_Lap_Timer/session-2026-05-05.bin");
  const auto expected = rinknav::test::load_json_file(data_dir + "/AMB_RC_Lap_Timer/session-2026-05-05.expected.json");
  for (std::size_t split : {std::size_t{1}, std::size_t{7}, std::size_t{31}, raw.size()}) {
    auto r = feed(bytes_of(raw), split, split);
    REQUIRE(r.records.size() == 43);
    CHECK(r.rejected == std::vector<errc>(15, errc::bad_crc));
    CHECK(r.records.front().tor == 0x001C);
    CHECK(std::holds_alternative<p3::unlock>(r.records.front().body));
    std::size_t statuses = 0;
    for (const auto& rec : r.records) statuses += std::holds_alternative<p3::status>(rec.body);
    CHECK(statuses == expected["torDistribution"]["0x0002"].get<std::size_t>());
    CHECK(r.records.back().decoder_id == expected["passingRecords"][0]["decoderId"].get<std::uint32_t>());
  }
}

TEST_CASE("P3 splitter resynchronises and reports bad input", "[protocol][p3]") {
  // Legend: G = garbage, F = a valid frame, X = frame with a flipped byte, T = truncated.
  const auto frame = p3::encode_passing({.passing_number = 7,
                                         .transponder = 102758186,
                                         .rtc_time_us = 1761855861817733ull,
                                         .strength = 133,
                                         .hits = 29,
                                         .flags = 0},
                                        786640);
  auto corrupt = frame;
  corrupt[12] ^= 0x01;
  std::vector<std::uint8_t> truncated(frame.begin(), frame.begin() + 20);
  const std::string junk = "ZX1ZPTFVQ";

  struct row {
    const char* legend;
    std::vector<std::vector<std::uint8_t>> parts;
    std::size_t records;
    std::vector<errc> rejected;
  };
  std::vector<std::uint8_t> junk_bytes(junk.begin(), junk.end());
  std::vector<std::uint8_t> bad_len = p3::record_builder(1).u32(0x03, 5).unescaped();
  bad_len[2] += 1;  // length field off by one, CRC recomputed so only the length is wrong
  bad_len[4] = bad_len[5] = 0;
  const auto crc = p3::record_crc(bad_len);
  bad_len[4] = static_cast<std::uint8_t>(crc);
  bad_len[5] = static_cast<std::uint8_t>(crc >> 8);
  std::vector<row> table = {
      {"G F", {junk_bytes, frame}, 1, {errc::garbage}},
      {"F F", {frame, frame}, 2, {}},
      {"T F", {truncated, frame}, 1, {errc::truncated}},
      {"X F", {corrupt, frame}, 1, {errc::bad_crc}},
      {"L F", {p3::escape(bad_len), frame}, 1, {errc::bad_length}},
      {"F G F G", {frame, junk_bytes, frame, junk_bytes}, 2, {errc::garbage, errc::garbage}},
  };
  for (const auto& t : table) {
    std::vector<std::uint8_t> wire;
    for (const auto& p : t.parts) wire.insert(wire.end(), p.begin(), p.end());
    for (std::size_t split = 1; split <= wire.size(); ++split) {
      INFO(t.legend << " split " << split);
      auto r = feed(wire, split);
      CHECK(r.records.size() == t.records);
      CHECK(r.rejected == t.rejected);
    }
  }
}

TEST_CASE("P3 oversize record is rejected and the next one is read", "[protocol][p3]") {
  std::vector<std::uint8_t> wire{p3::start_of_record};
  wire.insert(wire.end(), 3000, 0x11);
  auto frame = p3::encode_status({.noise = 9}, 1);
  wire.insert(wire.end(), frame.begin(), frame.end());
  auto r = feed(wire, wire.size());
  CHECK(r.rejected == std::vector<errc>{errc::too_long});
  CHECK(r.records.size() == 1);
}

TEST_CASE("P3 encoder escapes exactly 0x8D..0x8F and round-trips", "[protocol][p3]") {
  p3::passing p{.passing_number = 0x8D8E8F8Cu,
                .transponder = 0x8A8B8C8Du,
                .rtc_time_us = 0x8E8F00008D8C8B8Aull,
                .strength = 0x8F8E,
                .hits = 0x008D,
                .flags = 0,
                .tran_code = std::string("FL-94890")};
  auto wire = p3::encode_passing(p, 0x8E8E8E8Eu);
  // Inside the record no raw SOR/EOR/ESC except as escape pairs; 0x8A..0x8C stay raw.
  bool saw_raw_8a = false;
  for (std::size_t i = 1; i + 1 < wire.size(); ++i) {
    CHECK(wire[i] != p3::start_of_record);
    CHECK(wire[i] != p3::end_of_record);
    if (wire[i] == p3::escape_byte) CHECK((wire[i + 1] >= 0xAD && wire[i + 1] <= 0xAF));
    saw_raw_8a = saw_raw_8a || wire[i] == 0x8A;
  }
  CHECK(saw_raw_8a);
  auto r = feed(wire, 3, 5);
  REQUIRE(r.records.size() == 1);
  const auto& got = std::get<p3::passing>(r.records[0].body);
  CHECK(got.passing_number == p.passing_number);
  CHECK(got.transponder == p.transponder);
  CHECK(got.rtc_time_us == p.rtc_time_us);
  CHECK(got.strength == p.strength);
  CHECK(got.hits == p.hits);
  CHECK(got.tran_code == p.tran_code);
  CHECK(r.records[0].decoder_id == 0x8E8E8E8Eu);
}

// The frames below are written out by hand from the P3 framing as the public decoders
// document it (vmindru/ambp3client, hama-jp/AMB_RC_Lap_Timer): header 8E | ver | len16 LE | crc16 LE |
// flags16 | tor16, TLVs, 8F; 8D/8E/8F escaped as 8D, b+0x20; the CRC (poly 0x1021, init
// 0xFFFF, byte XORed after the table step) computed by a separate script over the unescaped
// record with its CRC field zeroed (its two published check values are in the CRC test above).
// They are not the project's encoder run backwards: a wrong length, tag, field order, escape or
// CRC in the encoder fails here.
TEST_CASE("P3 requests the server sends are the bytes the protocol describes", "[protocol][p3]") {
  // GET_TIME request, version 2, length 17: TLVs 01, 04, 05 empty (what ambp3client sends,
  // with the true version and length).
  CHECK(p3::encode_get_time_request() == from_hex("8e0211004e4e000024000100040005008f"));
  // RESEND 100..142 (TOR 0x0004, 0x01 FROM u32, 0x02 UNTIL u32), length 23, CRC 0x3823;
  // 142 = 0x8E travels as 8D AE.
  CHECK(p3::encode_resend(100, 142) == from_hex("8e02170023380000040001046400000002048dae0000008f"));
}

TEST_CASE("P3 GET_TIME reply written from the description decodes to its fields", "[protocol][p3]") {
  // 0x01 RTC_TIME u64 = 1700000000123456 µs, 0x04 FLAGS u16 = 0, 0x81 DECODER_ID u32 = 42;
  // length 31, CRC 0x285E.
  const auto reply = from_hex("8e021f005e2800002400010840222018240a06000402000081042a0000008f");
  p3::record rec;
  REQUIRE(p3::decode(reply, rec) == errc::ok);
  CHECK(rec.tor == 0x0024);
  CHECK(rec.decoder_id == 42u);
  const auto& gt = std::get<p3::get_time>(rec.body);
  CHECK(gt.rtc_time_us == 1700000000123456ull);
  CHECK(gt.flags == 0u);
  CHECK_FALSE(gt.is_request());
  // The project's reply encoder (the simulator's decoders) gives the same bytes.
  CHECK(p3::encode_get_time_reply(1700000000123456ull, 42) == reply);
}

TEST_CASE("P3 real PASSING and STATUS records decoded field by field by hand", "[protocol][p3][capture]") {
  // From tests/data/ambp3client/amb-short.out (an AMB RC decoder, 2019), its third line, read
  // by hand against the PASSING tag table of those decoders:
  //   8e 02 3300 53c8 0000 0100    v2, length 51, CRC 0xC853, flags 0, TOR PASSING
  //   01 04 51680200               passing_number 0x00026851 = 157777
  //   03 04 73d75600               transponder    0x0056D773 = 5691251
  //   04 08 88f2fab51e830500       rtc_time       0x0005831EB5FAF288 = 1551542808933000 µs
  //                                               (2019-03-02 16:06:48.933 on the decoder's clock)
  //   05 02 b200                   strength 178
  //   06 02 3400                   hits 52
  //   08 02 0000                   flags 0
  //   81 04 13180400               decoder_id 0x00041813 = 268307
  //   8f
  const auto passing_wire = from_hex(
      "8e02330053c800000100010451680200030473d75600040888f2fab51e8305000502b20006023400080200008104131804008f");
  auto r = feed(passing_wire, 5, 3);
  REQUIRE(r.records.size() == 1);
  const auto& rec = r.records[0];
  CHECK(rec.version == 2);
  CHECK(rec.tor == 0x0001);
  CHECK(rec.decoder_id == 268307u);
  CHECK(rec.unknown.empty());
  const auto& p = std::get<p3::passing>(rec.body);
  CHECK(p.passing_number == 157777u);
  CHECK(p.transponder == 5691251u);
  CHECK(p.rtc_time_us == 1551542808933000ull);
  CHECK(p.strength == 178u);
  CHECK(p.hits == 52u);
  CHECK(p.flags == 0u);
  CHECK_FALSE(p.tran_code);
  // Its first line, a STATUS:
  //   8e 02 1f00 f389 0000 0200    v2, length 31, CRC 0x89F3, TOR STATUS
  //   01 02 2800                   noise 40
  //   07 02 1600                   temperature 22
  //   0c 01 76                     input voltage 118 dV = 11.8 V
  //   06 01 00                     gps 0
  //   81 04 13180400               decoder_id 268307
  const auto status_wire = from_hex("8e021f00f3890000020001022800070216000c01760601008104131804008f");
  auto s = feed(status_wire, status_wire.size());
  REQUIRE(s.records.size() == 1);
  CHECK(s.records[0].tor == 0x0002);
  CHECK(s.records[0].decoder_id == 268307u);
  const auto& st = std::get<p3::status>(s.records[0].body);
  CHECK(st.noise == 40u);
  CHECK(st.temperature == 22);
  CHECK(st.input_voltage_dv == 118u);
  CHECK(st.gps == 0u);
  // One bit flipped in the rtc field: the CRC no longer holds, and nothing is decoded.
  auto broken = passing_wire;
  broken[30] ^= 0x01;
  p3::record rec2;
  CHECK(p3::decode(broken, rec2) == errc::bad_crc);
}

TEST_CASE("P3 unknown tags and record types are kept, not errors", "[protocol][p3]") {
  auto wire = p3::record_builder(0x0045).u32(0x07, 99).u32(0x81, 5).wire();
  p3::record rec;
  auto r = feed(wire, wire.size());
  REQUIRE(r.records.size() == 1);
  CHECK(std::holds_alternative<p3::other>(r.records[0].body));
  CHECK(r.records[0].unknown.size() == 1);
  CHECK(r.records[0].decoder_id == 5u);
  CHECK(p3::tor_name(0x0045) == "0x0045");
  // A PASSING with an extra unknown tag still yields its known fields.
  auto wire2 = p3::record_builder(1).u32(0x03, 77).u8(0x99, 1).u64(0x04, 5).wire();
  auto r2 = feed(wire2, wire2.size());
  REQUIRE(r2.records.size() == 1);
  CHECK(std::get<p3::passing>(r2.records[0].body).transponder == 77u);
  CHECK(r2.records[0].unknown.at(0).tag == 0x99);
}

TEST_CASE("P3 version 1 frames decode", "[protocol][p3]") {
  auto wire = p3::record_builder(1, 1)
                  .u32(0x01, 17)
                  .u32(0x03, 4683575)
                  .u16(0x05, 69)
                  .u16(0x06, 108)
                  .u8(0x02, 1)
                  .u16(0x08, 0)
                  .u64(0x04, 2842824000ull)
                  .u32(0x81, 0x020254)
                  .wire();
  p3::record rec;
  REQUIRE(p3::decode(wire, rec) == errc::ok);
  CHECK(rec.version == 1);
  CHECK(std::get<p3::passing>(rec.body).rtc_time_us == 2842824000ull);
  std::vector<std::uint8_t> v3 = p3::record_builder(1, 3).u32(0x03, 1).unescaped();
  CHECK(p3::decode(v3, rec) == errc::bad_version);
}

TEST_CASE("P3 TLV overrun is a length error, never a read past the end", "[protocol][p3]") {
  auto r = p3::record_builder(1).u32(0x03, 1).unescaped();
  r[11] = 40;  // TLV claims 40 bytes
  r[4] = r[5] = 0;
  auto crc = p3::record_crc(r);
  r[4] = static_cast<std::uint8_t>(crc);
  r[5] = static_cast<std::uint8_t>(crc >> 8);
  p3::record rec;
  CHECK(p3::decode(r, rec) == errc::bad_length);
  std::vector<std::uint8_t> tiny{0x8E, 0x8F};
  CHECK(p3::decode(tiny, rec) == errc::bad_length);
}
