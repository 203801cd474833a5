// A dashboard connection's queue on its own: what it writes, in what order, and what it drops
// when the client falls behind (no socket: the session writes what pop() gives it).
#include "server/net/send_queue.hpp"

#include <catch2/catch.hpp>

using rinknav::net::send_queue;
using kind = send_queue::entry::kind;

namespace {
send_queue::text text(const std::string& s) { return std::make_shared<const std::string>(s); }

std::vector<std::string> texts(const std::vector<send_queue::text>& v) {
  std::vector<std::string> out;
  for (const auto& t : v) out.push_back(*t);
  return out;
}

/// Everything queued, in order: "E:x" an event, "S:x" an estimate, "F:x[a,b]" a frame and its events.
std::vector<std::string> drain(send_queue& q) {
  std::vector<std::string> out;
  while (!q.empty()) {
    const auto e = q.pop();
    if (e.what == kind::event) out.push_back("E:" + *e.json);
    if (e.what == kind::estimate) out.push_back("S:" + *e.json);
    if (e.what == kind::frame) {
      std::string f = "F:" + *e.json + "[";
      for (const auto& ev : texts(e.events)) f += (f.back() == '[' ? "" : ",") + ev;
      out.push_back(f + "]");
    }
  }
  return out;
}
}  // namespace

TEST_CASE("send_queue: a frame carries the events held since the previous one, in order", "[net]") {
  send_queue q(8, 100, 8);
  REQUIRE(q.push_event(text("hello")));
  REQUIRE(q.hold_event(text("p1")));
  REQUIRE(q.hold_event(text("p2")));
  CHECK(q.push_frame(text("f1")) == 0);
  CHECK(q.push_frame(text("f2")) == 0);
  REQUIRE(q.hold_event(text("lap")));
  CHECK(q.held_events() == 3);
  CHECK(q.push_frame(text("f3")) == 0);
  CHECK(drain(q) == std::vector<std::string>{"E:hello", "F:f1[p1,p2]", "F:f2[]", "F:f3[lap]"});
  CHECK(q.held_events() == 0);
}

TEST_CASE("send_queue: a client behind drops its oldest frames, never an event, and frames stay in time order",
          "[net]") {
  send_queue q(4, 100, 8);
  q.push_event(text("hello"));
  for (int i = 1; i <= 3; ++i) {
    q.hold_event(text("e" + std::to_string(i)));
    CHECK(q.push_frame(text("f" + std::to_string(i))) == 0);
  }
  // WHEN two more frames come to the full queue: f1 and then f2 go, their events to the next
  q.hold_event(text("e4"));
  CHECK(q.push_frame(text("f4")) == 1);
  q.hold_event(text("e5"));
  CHECK(q.push_frame(text("f5")) == 1);
  CHECK(q.size() == 4);
  CHECK(q.held_events() == 5);
  CHECK(drain(q) == std::vector<std::string>{"E:hello", "F:f3[e1,e2,e3]", "F:f4[e4]", "F:f5[e5]"});
  // AND beyond max_frames waiting (far under the soft cap) the oldest frame goes the same way:
  // a slow dashboard holds the newest frames only, not 256 of them
  send_queue few(256, 100, 2);
  few.push_event(text("hello"));
  for (int i = 1; i <= 4; ++i) {
    few.hold_event(text("e" + std::to_string(i)));
    CHECK(few.push_frame(text("f" + std::to_string(i))) == (i > 2 ? 1u : 0u));
  }
  CHECK(drain(few) == std::vector<std::string>{"E:hello", "F:f3[e1,e2,e3]", "F:f4[e4]"});
  few.push_frame(text("f5"));  // the count of frames waiting follows what was written
  few.push_frame(text("f6"));
  CHECK(few.push_frame(text("f7")) == 1);
  CHECK(drain(few) == std::vector<std::string>{"F:f6[]", "F:f7[]"});
  // AND a queue of events only stays whole (they are never dropped), up to the hard cap
  send_queue events(2, 3, 8);
  CHECK(events.push_event(text("a")));
  CHECK(events.push_event(text("b")));
  CHECK(events.push_event(text("c")));
  CHECK(events.push_frame(text("f")) == 0);  // nothing to drop: queued anyway
  CHECK_FALSE(events.push_event(text("d")));
  CHECK(drain(events) == std::vector<std::string>{"E:a", "E:b", "E:c", "F:f[]"});
}

TEST_CASE(
    "send_queue: estimates replace their skater's queued one when behind, held events go as messages when "
    "the client stops taking frames",
    "[net]") {
  send_queue q(3, 100, 8);
  q.push_estimate("s1", text("s1a"));
  q.push_estimate("s2", text("s2a"));
  q.push_estimate("s1", text("s1b"));
  CHECK(q.push_estimate("s2", text("s2b")) == 1);  // replaces s2a, where it was
  CHECK(q.push_estimate("s3", text("s3a")) == 1);  // drops the oldest, s1a
  CHECK(drain(q) == std::vector<std::string>{"S:s2b", "S:s1b", "S:s3a"});
  // A client that took frames and now takes estimates: its held events come as messages, and
  // a dropped frame's events stay where it was, as messages
  send_queue r(2, 100, 8);
  r.hold_event(text("e1"));
  r.push_frame(text("f1"));
  r.hold_event(text("e2"));
  r.release_held();
  CHECK(r.held_events() == 1);                   // e1, in f1
  CHECK(r.push_estimate("s1", text("x")) == 1);  // the queue (f1, e2) is full: f1 goes
  CHECK(r.held_events() == 0);
  CHECK(drain(r) == std::vector<std::string>{"E:e1", "E:e2", "S:x"});
  // and events held over the hard cap are refused (the client is gone)
  send_queue h(4, 2, 8);
  CHECK(h.hold_event(text("a")));
  CHECK(h.hold_event(text("b")));
  CHECK_FALSE(h.hold_event(text("c")));
}
