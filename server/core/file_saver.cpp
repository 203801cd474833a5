#include "server/core/file_saver.hpp"

#include <utility>

#include "server/core/recorder.hpp"

namespace rinknav::core {

file_saver::file_saver() : worker_([this] { run(); }) {}

file_saver::~file_saver() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  worker_.join();
}

void file_saver::save(std::string path, std::string text, done_fn done) {
  {
    std::lock_guard lock(mutex_);
    jobs_.push_back({std::move(path), std::move(text), std::move(done)});
  }
  wake_.notify_one();
}

void file_saver::wait_idle() {
  std::unique_lock lock(mutex_);
  idle_.wait(lock, [&] { return jobs_.empty() && !busy_; });
}

void file_saver::run() {
  std::unique_lock lock(mutex_);
  for (;;) {
    wake_.wait(lock, [&] { return stopping_ || !jobs_.empty(); });
    if (jobs_.empty()) return;  // stopping, and every save done
    job j = std::move(jobs_.front());
    jobs_.pop_front();
    busy_ = true;
    lock.unlock();
    const bool ok = write_file_atomically(j.path, j.text);
    if (j.done) j.done(ok);
    lock.lock();
    busy_ = false;
    if (jobs_.empty()) idle_.notify_all();
  }
}

}  // namespace rinknav::core
