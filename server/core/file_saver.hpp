#pragma once
/// Files replaced whole (write_file_atomically: written beside, synced, renamed) on a thread of
/// the saver's own, so the network thread never waits for the disk: the decoders' memory's
/// fsync held rinknavd's thread 2–4 ms every second at 500 phones here, and an SD card's takes
/// tens of ms. One save at a time, in the order asked; no sockets, no asio.
#include <condition_variable>
#include <deque>
#include <functional>
#include <mutex>
#include <string>
#include <thread>

namespace rinknav::core {

class file_saver {
 public:
  /// Called on the saver's thread once the file is replaced (true) or could not be (false).
  using done_fn = std::function<void(bool ok)>;

  file_saver();
  /// Finishes the saves asked for, then stops.
  ~file_saver();
  file_saver(const file_saver&) = delete;
  file_saver& operator=(const file_saver&) = delete;

  void save(std::string path, std::string text, done_fn done);
  /// Returns once every save asked for so far is done.
  void wait_idle();

 private:
  struct job {
    std::string path, text;
    done_fn done;
  };
  void run();

  std::mutex mutex_;
  std::condition_variable wake_, idle_;
  std::deque<job> jobs_;
  bool busy_ = false, stopping_ = false;
  std::thread worker_;  ///< last: started once the rest is made
};

}  // namespace rinknav::core
