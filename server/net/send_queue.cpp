#include "server/net/send_queue.hpp"

#include <algorithm>
#include <iterator>
#include <utility>

namespace rinknav::net {

bool send_queue::push_event(text json) {
  if (queue_.size() >= hard_cap_) return false;
  queue_.push_back({entry::kind::event, {}, std::move(json), {}});
  return true;
}

bool send_queue::hold_event(text json) {
  if (held_events_ >= hard_cap_) return false;
  held_.push_back(std::move(json));
  ++held_events_;
  return true;
}

void send_queue::release_held() {
  held_events_ -= held_.size();
  for (auto& json : std::exchange(held_, {})) queue_.push_back({entry::kind::event, {}, std::move(json), {}});
}

std::size_t send_queue::push_estimate(const std::string& skater, text json) {
  entry e{entry::kind::estimate, skater, std::move(json), {}};
  std::size_t dropped = 0;
  if (queue_.size() >= soft_cap_) {
    for (auto& q : queue_) {
      if (q.what == entry::kind::estimate && q.skater == skater) {
        q.json = std::move(e.json);
        return 1;
      }
    }
    dropped = make_room(e, false);
  }
  queue_.push_back(std::move(e));
  return dropped;
}

std::size_t send_queue::push_frame(text json) {
  entry e{entry::kind::frame, {}, std::move(json), std::exchange(held_, {})};
  std::size_t dropped = 0;
  if (frames_ >= max_frames_)
    dropped = make_room(e, true);
  else if (queue_.size() >= soft_cap_)
    dropped = make_room(e, false);
  queue_.push_back(std::move(e));
  ++frames_;
  return dropped;
}

/// Drops the oldest frame (frames_only), else the oldest estimate or frame. A frame's events
/// go to the next frame queued (or to `next`, being queued) ahead of its own; with no frame
/// after it (the client has stopped taking frames) they stay where the frame was, as messages.
std::size_t send_queue::make_room(entry& next, bool frames_only) {
  const auto is_frame = [](const entry& q) { return q.what == entry::kind::frame; };
  auto it = std::find_if(queue_.begin(), queue_.end(),
                         [&](const entry& q) { return frames_only ? is_frame(q) : q.what != entry::kind::event; });
  if (it == queue_.end()) return 0;
  if (is_frame(*it)) --frames_;
  auto events = std::move(it->events);
  it = queue_.erase(it);
  if (events.empty()) return 1;
  const auto later = std::find_if(it, queue_.end(), is_frame);
  if (later != queue_.end() || is_frame(next)) {
    auto& to = later != queue_.end() ? later->events : next.events;
    to.insert(to.begin(), std::make_move_iterator(events.begin()), std::make_move_iterator(events.end()));
    return 1;
  }
  held_events_ -= events.size();
  for (auto& json : events) it = std::next(queue_.insert(it, entry{entry::kind::event, {}, std::move(json), {}}));
  return 1;
}

send_queue::entry send_queue::pop() {
  entry e = std::move(queue_.front());
  queue_.pop_front();
  held_events_ -= e.events.size();
  if (e.what == entry::kind::frame) --frames_;
  return e;
}

}  // namespace rinknav::net
