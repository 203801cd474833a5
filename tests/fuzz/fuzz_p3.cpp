// libFuzzer target: what a bridge link carries (the hello line, then P3; back from the server,
// acknowledgement lines between P3): the hello and ack parsers, the stream splitter and the
// record decoder must never crash, hang or read out of bounds.
#include <cstddef>
#include <cstdint>

#include <cstdlib>
#include <string>

#include "protocol/bridge_hello.hpp"
#include "protocol/p3.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  namespace p3 = rinknav::protocol::p3;
  p3::stream_splitter sp;
  std::span<const std::uint8_t> in(data, size);
  rinknav::protocol::bridge_hello said;
  rinknav::protocol::errc hello;
  const std::size_t hello_bytes = rinknav::protocol::parse_bridge_hello(in, said, hello);
  if (hello_bytes > size || (hello == rinknav::protocol::errc::ok) != (hello_bytes > 0)) std::abort();
  std::uint64_t acked = 0;
  rinknav::protocol::errc ack;
  const std::size_t ack_bytes = rinknav::protocol::parse_bridge_ack(in, acked, ack);
  if (ack_bytes > size || (ack == rinknav::protocol::errc::ok) != (ack_bytes > 0) || acked >= (1ULL << 63))
    std::abort();
  // Feed in two uneven halves so partial-record state is exercised too.
  for (auto part : {in.first(size / 3), in.subspan(size / 3)}) {
    while (!part.empty()) {
      rinknav::protocol::errc st;
      part = part.subspan(sp.put(part, st));
      if (st == rinknav::protocol::errc::need_more) break;
      if (st != rinknav::protocol::errc::ok) continue;
      p3::record rec;
      (void)p3::decode(sp.record(), rec);
    }
  }
  p3::record rec;
  (void)p3::decode(in, rec);  // direct decode of arbitrary "unescaped" bytes
  return 0;
}
