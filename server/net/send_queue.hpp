#pragma once
/// What one dashboard connection has yet to write: events (never dropped), estimates and
/// frames (the oldest dropped when the client falls behind), and the events held for a
/// client that takes frames, which go in its next frame. No I/O: the session writes what
/// pop() gives it.

#include <cstddef>
#include <deque>
#include <memory>
#include <string>
#include <vector>

namespace rinknav::net {

class send_queue {
 public:
  using text = std::shared_ptr<const std::string>;
  struct entry {
    enum class kind { event, estimate, frame } what;
    std::string skater;  ///< estimates only
    text json;
    std::vector<text> events;  ///< frames only: the events since the previous frame, in order
  };

  /// Over soft_cap entries a new estimate or frame drops an older one, and over max_frames
  /// frames a new frame drops the oldest (a dashboard draws the newest: a slow one kept 256
  /// frames of 120 kB at 500 skaters); over hard_cap events (queued or held) the client is gone.
  send_queue(std::size_t soft_cap, std::size_t hard_cap, std::size_t max_frames)
      : soft_cap_(soft_cap), hard_cap_(hard_cap), max_frames_(max_frames) {}

  /// An event as a message of its own; false over the hard cap (nothing queued).
  bool push_event(text json);
  /// An event for the next frame; false over the hard cap (nothing held).
  bool hold_event(text json);
  /// The events held go as messages (the client no longer takes frames).
  void release_held();
  /// An estimate: over the soft cap it replaces the queued one of the same skater, else the
  /// oldest estimate or frame is dropped. Returns how many were dropped (0 or 1).
  std::size_t push_estimate(const std::string& skater, text json);
  /// A frame, carrying the events held: over max_frames the oldest frame is dropped, over the
  /// soft cap the oldest estimate or frame, a dropped frame's events going to the next frame
  /// ahead of its own (frames stay in time order, events in theirs). Returns how many were
  /// dropped (0 or 1).
  std::size_t push_frame(text json);

  bool empty() const noexcept { return queue_.empty(); }
  std::size_t size() const noexcept { return queue_.size(); }
  /// Events held for frames, here and in the frames queued.
  std::size_t held_events() const noexcept { return held_events_; }
  /// The next entry to write (the queue must not be empty).
  entry pop();

 private:
  std::size_t make_room(entry& next, bool frames_only);

  std::size_t soft_cap_, hard_cap_, max_frames_;
  std::size_t frames_ = 0;  ///< frames queued
  std::deque<entry> queue_;
  std::vector<text> held_;
  std::size_t held_events_ = 0;
};

}  // namespace rinknav::net
