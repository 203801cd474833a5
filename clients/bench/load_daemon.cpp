// rinknav-bench load --daemon: the daemon as a rink runs it, measured from outside. rinknavd
// (a real process, recording on) gets N phones at 100 Hz from rinknav-sim's moving skaters
// (SensorLog JSON and CSV, sendmmsg, a separate process), one P3 decoder per loop with their
// passings (late, as on a rink), and M WebSocket subscribers; a bare recvmmsg receiver gets the
// same datagrams in the same run, so the daemon's cost can be put beside what the machine
// allows. Figures from /metrics, /proc and the subscribers' sockets; nothing is asserted.
#include "clients/bench/load_daemon.hpp"

#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

namespace rinknav::bench {
namespace {

namespace fs = std::filesystem;

struct options {
  int phones = 200, subscribers = 10, csv_every = 2;
  double rate_hz = 25, seconds = 15, warmup_s = 15;
  bool frames = true, json = false;
  std::string rinknavd, sim;
};

double wall_s() { return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count(); }

pid_t spawn(const std::vector<std::string>& args, const std::string& log) {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  pid_t pid = -1;
  if (posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ) != 0) pid = -1;
  posix_spawn_file_actions_destroy(&fa);
  return pid;
}

void stop(pid_t pid) {
  if (pid <= 0) return;
  ::kill(pid, SIGTERM);
  for (int i = 0; i < 100; ++i) {
    if (::waitpid(pid, nullptr, WNOHANG) == pid) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ::kill(pid, SIGKILL);
  ::waitpid(pid, nullptr, 0);
}

/// user + system CPU seconds and resident bytes of a process, from /proc: the CPU time from
/// each thread's schedstat, in ns (stat's ticks are 10 ms: a few phones' bare receiver spends
/// less than one in a short run).
struct proc_usage {
  double cpu_s = 0;
  double rss_mb = 0;
};
proc_usage usage_of(pid_t pid) {
  proc_usage u;
  std::error_code ec;
  for (const auto& task : fs::directory_iterator("/proc/" + std::to_string(pid) + "/task", ec)) {
    std::ifstream in(task.path() / "schedstat");
    double on_cpu_ns = 0;
    if (in >> on_cpu_ns) u.cpu_s += on_cpu_ns / 1e9;
  }
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  std::string text((std::istreambuf_iterator<char>(stat)), std::istreambuf_iterator<char>());
  const auto close = text.rfind(')');  // the command name may hold spaces
  if (close == std::string::npos) return u;
  std::istringstream rest(text.substr(close + 2));
  std::vector<std::string> f;
  for (std::string x; rest >> x;) f.push_back(x);
  // After the name: state(3) ... rss(24), counted from field 3.
  if (f.size() > 21) {
    u.rss_mb = std::stod(f[21]) * static_cast<double>(::sysconf(_SC_PAGESIZE)) / 1e6;
  }
  return u;
}

/// Seconds a process's main thread (the daemon's hub) has waited on a run queue for a CPU,
/// from /proc/PID/schedstat: what the machine, not the daemon, adds to its latency.
double run_queue_wait_s(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/schedstat");
  double on_cpu_ns = 0, waiting_ns = 0;
  if (!(in >> on_cpu_ns >> waiting_ns)) return 0;
  return waiting_ns / 1e9;
}

/// The machine's CPU time so far, busy and in all (every CPU), from /proc/stat.
struct machine_time {
  double busy = 0, total = 0;
};
machine_time machine_now() {
  std::ifstream in("/proc/stat");
  std::string cpu;
  machine_time m;
  in >> cpu;
  for (int i = 0; i < 8; ++i) {  // user nice system idle iowait irq softirq steal
    double v = 0;
    if (!(in >> v)) break;
    m.total += v;
    if (i != 3 && i != 4) m.busy += v;
  }
  return m;
}

/// Datagrams the kernel dropped on a local UDP port (receive buffer full), from /proc/net/udp.
std::uint64_t kernel_drops(std::uint16_t port) {
  std::ifstream in("/proc/net/udp");
  std::string line;
  std::getline(in, line);
  char want[8];
  std::snprintf(want, sizeof want, ":%04X", port);
  std::uint64_t drops = 0;
  while (std::getline(in, line)) {
    std::istringstream f(line);
    std::vector<std::string> v;
    for (std::string x; f >> x;) v.push_back(x);
    if (v.size() >= 13 && v[1].size() > 5 && v[1].substr(v[1].size() - 5) == want) drops += std::stoull(v[12]);
  }
  return drops;
}

/// A TCP connection to 127.0.0.1:port, from 127.0.0.from_host (the daemon caps connections
/// per address: the bench's many dashboards come from several, as tablets would).
int connect_local(std::uint16_t port, int from_host = 1) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (from_host != 1) {
    sockaddr_in local{};
    local.sin_family = AF_INET;
    local.sin_addr.s_addr = htonl(INADDR_LOOPBACK - 1 + static_cast<std::uint32_t>(from_host));
    ::bind(fd, reinterpret_cast<sockaddr*>(&local), sizeof local);
  }
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port);
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

bool write_all(int fd, std::string_view s) {
  while (!s.empty()) {
    const auto n = ::write(fd, s.data(), s.size());
    if (n <= 0) return false;
    s.remove_prefix(static_cast<std::size_t>(n));
  }
  return true;
}

/// GET /metrics, parsed into name{labels} -> value.
std::map<std::string, double> scrape(std::uint16_t http_port) {
  std::map<std::string, double> m;
  const int fd = connect_local(http_port);
  if (fd < 0) return m;
  write_all(fd, "GET /metrics HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n");
  std::string body;
  char buf[65536];
  for (ssize_t n; (n = ::read(fd, buf, sizeof buf)) > 0;) body.append(buf, static_cast<std::size_t>(n));
  ::close(fd);
  std::istringstream in(body.substr(std::min(body.size(), body.find("\r\n\r\n") + 4)));
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#') continue;
    const auto sp = line.rfind(' ');
    if (sp == std::string::npos) continue;
    m[line.substr(0, sp)] = std::atof(line.c_str() + sp + 1);
  }
  return m;
}

/// A Prometheus histogram's increase between two scrapes: (upper bound, cumulative count)
/// for each bucket, +Inf last; empty without the histogram.
std::vector<std::pair<double, double>> histogram_increase(const std::map<std::string, double>& a,
                                                          const std::map<std::string, double>& b,
                                                          const std::string& name) {
  std::vector<std::pair<double, double>> buckets;
  const std::string prefix = name + "_bucket{le=\"";
  for (auto it = b.lower_bound(prefix); it != b.end() && it->first.rfind(prefix, 0) == 0; ++it) {
    const std::string le = it->first.substr(prefix.size(), it->first.size() - prefix.size() - 2);
    const double bound = le == "+Inf" ? INFINITY : std::atof(le.c_str());
    const auto before = a.find(it->first);
    buckets.emplace_back(bound, it->second - (before == a.end() ? 0 : before->second));
  }
  std::sort(buckets.begin(), buckets.end());
  return buckets;
}

/// The quantile q of a histogram's increase, as the upper bound of the bucket it falls in
/// (seconds); -1 without observations.
double histogram_quantile(const std::map<std::string, double>& a, const std::map<std::string, double>& b,
                          const std::string& name, double q) {
  const auto buckets = histogram_increase(a, b, name);
  if (buckets.empty() || buckets.back().second <= 0) return -1;
  const double total = buckets.back().second;
  for (const auto& [le, n] : buckets)
    if (n >= q * total) return le;
  return INFINITY;
}

/// The share of a histogram's increase within `bound_s` (one of its bucket bounds); -1
/// without observations. Finer than a quantile's bucket.
double histogram_share_within(const std::map<std::string, double>& a, const std::map<std::string, double>& b,
                              const std::string& name, double bound_s) {
  const auto buckets = histogram_increase(a, b, name);
  if (buckets.empty() || buckets.back().second <= 0) return -1;
  for (const auto& [le, n] : buckets)
    if (std::abs(le - bound_s) < 1e-12) return n / buckets.back().second;
  return -1;
}

double get(const std::map<std::string, double>& m, const std::string& k) {
  const auto it = m.find(k);
  return it == m.end() ? 0 : it->second;
}

/// A bare receiver (what the machine allows): recvmmsg in batches of 64, nothing else but the
/// kernel's receive timestamp of each datagram (the daemon reads it too), so that its wait in
/// the socket — what the machine alone adds to the latency — is measured beside the daemon's.
/// Runs in a forked child; its counts are in shared memory.
struct bare_receiver {
  static constexpr int wait_buckets = 1000;  ///< 0.1 ms each up to 100 ms, then one beyond
  static constexpr double wait_bucket_s = 100e-6;
  struct shared_counts {
    std::atomic<std::uint64_t> datagrams{0};
    std::array<std::atomic<std::uint64_t>, wait_buckets + 1> wait{};
    std::atomic<std::int64_t> max_wait_ns{0};  ///< since the parent last set it to 0
  };
  /// The waits counted so far, by bucket (a snapshot: the window is the difference of two).
  struct waits {
    std::array<std::uint64_t, wait_buckets + 1> n{};
  };
  pid_t pid = -1;
  std::uint16_t port = 0;
  shared_counts* counts = nullptr;
  std::uint64_t datagrams() const { return counts->datagrams.load(); }
  /// The largest wait since the last call (the window's, called at its start and end).
  double take_max_wait_s() { return 1e-9 * static_cast<double>(counts->max_wait_ns.exchange(0)); }
  waits waits_now() const {
    waits w;
    for (int i = 0; i <= wait_buckets; ++i)
      w.n[static_cast<std::size_t>(i)] = counts->wait[static_cast<std::size_t>(i)].load();
    return w;
  }
  void start() {
    void* shared = ::mmap(nullptr, sizeof(shared_counts), PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
    counts = new (shared) shared_counts();
    const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
    const int buf = 4 * 1024 * 1024;  // as the daemon's
    ::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &buf, sizeof buf);
    const int on = 1;
    ::setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
    socklen_t len = sizeof a;
    ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
    port = ntohs(a.sin_port);
    pid = ::fork();
    if (pid == 0) {
      constexpr unsigned batch = 64;
      std::vector<char> bufs(batch * 65536);
      std::vector<mmsghdr> msgs(batch);
      std::vector<iovec> iov(batch);
      std::vector<std::array<char, CMSG_SPACE(sizeof(timespec))>> control(batch);
      for (;;) {
        for (unsigned k = 0; k < batch; ++k) {
          iov[k] = {bufs.data() + k * 65536, 65536};
          msgs[k].msg_hdr = {};
          msgs[k].msg_hdr.msg_iov = &iov[k];
          msgs[k].msg_hdr.msg_iovlen = 1;
          msgs[k].msg_hdr.msg_control = control[k].data();
          msgs[k].msg_hdr.msg_controllen = control[k].size();
        }
        const int n = ::recvmmsg(fd, msgs.data(), batch, MSG_WAITFORONE, nullptr);
        if (n <= 0) continue;
        timespec now{};
        ::clock_gettime(CLOCK_REALTIME, &now);
        for (int k = 0; k < n; ++k) {
          msghdr& h = msgs[static_cast<std::size_t>(k)].msg_hdr;
          for (cmsghdr* c = CMSG_FIRSTHDR(&h); c; c = CMSG_NXTHDR(&h, c)) {
            if (c->cmsg_level != SOL_SOCKET || c->cmsg_type != SCM_TIMESTAMPNS) continue;
            timespec ts{};
            std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
            const std::int64_t wait_ns =
                (static_cast<std::int64_t>(now.tv_sec) - ts.tv_sec) * 1'000'000'000 + (now.tv_nsec - ts.tv_nsec);
            const auto bucket = static_cast<std::size_t>(
                std::clamp(static_cast<double>(wait_ns) * 1e-9 / wait_bucket_s, 0.0, double{wait_buckets}));
            counts->wait[bucket].fetch_add(1, std::memory_order_relaxed);
            std::int64_t seen = counts->max_wait_ns.load(std::memory_order_relaxed);
            while (wait_ns > seen && !counts->max_wait_ns.compare_exchange_weak(seen, wait_ns)) {
            }
          }
        }
        counts->datagrams.fetch_add(static_cast<std::uint64_t>(n), std::memory_order_relaxed);
      }
    }
    ::close(fd);
  }
  /// The quantile q of the waits between two snapshots, as its bucket's upper bound (s); -1
  /// without any, infinity beyond the last bound (100 ms).
  static double quantile(const waits& a, const waits& b, double q) {
    std::uint64_t total = 0;
    for (int i = 0; i <= wait_buckets; ++i)
      total += b.n[static_cast<std::size_t>(i)] - a.n[static_cast<std::size_t>(i)];
    if (total == 0) return -1;
    std::uint64_t cum = 0;
    for (int i = 0; i < wait_buckets; ++i) {
      cum += b.n[static_cast<std::size_t>(i)] - a.n[static_cast<std::size_t>(i)];
      if (static_cast<double>(cum) >= q * static_cast<double>(total)) return (i + 1) * wait_bucket_s;
    }
    return INFINITY;
  }
  /// The share of the waits between two snapshots within `bound_s` (a multiple of 0.1 ms).
  static double share_within(const waits& a, const waits& b, double bound_s) {
    std::uint64_t total = 0, within = 0;
    const int last = static_cast<int>(std::lround(bound_s / wait_bucket_s));
    for (int i = 0; i <= wait_buckets; ++i) {
      const std::uint64_t d = b.n[static_cast<std::size_t>(i)] - a.n[static_cast<std::size_t>(i)];
      total += d;
      if (i < last) within += d;
    }
    return total == 0 ? -1 : static_cast<double>(within) / static_cast<double>(total);
  }
};

/// WebSocket subscribers (RFC 6455 by hand: an upgrade, one masked subscribe, unmasked
/// server frames read and counted, a ping answered) polled by one thread, as light as a
/// client can be.
struct subscribers {
  struct client {
    int fd = -1;
    std::string in;
    std::string message;  ///< a fragmented message so far
    bool upgraded = false, closed = false;
    std::uint64_t messages = 0, estimates = 0, events = 0, bytes = 0;
  };
  std::vector<client> clients;
  std::atomic<bool> measuring{false}, done{false};
  std::vector<double> ages_s;  ///< receive time minus each estimate's t, while measuring
  std::uint64_t estimate_frames = 0, single_estimates = 0;

  bool connect(int n, std::uint16_t port, const std::string& subscribe) {
    for (int i = 0; i < n; ++i) {
      client c;
      c.fd = connect_local(port, 2 + i / 16);
      if (c.fd < 0) return false;
      write_all(c.fd,
                "GET /ws HTTP/1.1\r\nHost: localhost\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n");
      // The 101 first: a client sends no frame before it (RFC 6455 §4.1).
      char b[4096];
      while (c.in.find("\r\n\r\n") == std::string::npos) {
        const auto n = ::read(c.fd, b, sizeof b);
        if (n <= 0) return false;
        c.in.append(b, static_cast<std::size_t>(n));
      }
      if (c.in.rfind("HTTP/1.1 101", 0) != 0) return false;
      c.in.erase(0, c.in.find("\r\n\r\n") + 4);
      c.upgraded = true;
      // One masked text frame (mask 0: the payload as it is), its length in the shortest form
      // (RFC 6455 §5.2: servers refuse others).
      std::string frame;
      frame += static_cast<char>(0x81);
      if (subscribe.size() < 126) {
        frame += static_cast<char>(0x80 | subscribe.size());
      } else {
        frame += static_cast<char>(0x80 | 126);
        frame += static_cast<char>(subscribe.size() >> 8);
        frame += static_cast<char>(subscribe.size() & 0xff);
      }
      frame += std::string(4, '\0');
      frame += subscribe;
      write_all(c.fd, frame);
      ::fcntl(c.fd, F_SETFL, O_NONBLOCK);
      clients.push_back(std::move(c));
    }
    return true;
  }

  void on_message(client& c, std::string_view m, double now_s) {
    const bool measure = measuring.load(std::memory_order_relaxed);
    if (measure) ++c.messages;
    // An estimates frame, or single estimates: each "t" after an estimate's type is its time.
    const bool frame = m.rfind("{\"type\":\"estimates\"", 0) == 0;
    if (!frame && m.rfind("{\"type\":\"estimate\"", 0) != 0) {
      if (measure) ++c.events;  // a passing, lap, split or status on its own
      return;
    }
    if (measure) (frame ? estimate_frames : single_estimates)++;
    // One pass over the messages in it (this thread reads 150 MB/s at 500 skaters): its
    // estimates, then a frame's events (passings, laps, ...).
    constexpr std::string_view estimate_start = "{\"type\":\"estimate\"";
    for (std::size_t p = frame ? 1 : 0; (p = m.find("{\"type\":\"", p)) != std::string_view::npos; ++p) {
      if (m.compare(p, estimate_start.size(), estimate_start) != 0) {
        if (measure) ++c.events;
        continue;
      }
      if (measure) ++c.estimates;
      const auto t = m.find("\"t\":", p);
      if (measure && t != std::string_view::npos && ages_s.size() < 20'000'000)
        ages_s.push_back(now_s - std::atof(std::string(m.substr(t + 4, 24)).c_str()));
    }
  }

  void run() {
    std::vector<pollfd> fds;
    for (auto& c : clients) fds.push_back({c.fd, POLLIN, 0});
    std::vector<char> buf(1 << 20);
    while (!done) {
      if (::poll(fds.data(), fds.size(), 100) <= 0) continue;
      const double now_s = wall_s();
      for (std::size_t i = 0; i < fds.size(); ++i) {
        if (!(fds[i].revents & POLLIN)) continue;
        auto& c = clients[i];
        const auto n = ::read(c.fd, buf.data(), buf.size());
        if (n == 0 || (n < 0 && errno != EAGAIN && errno != EINTR)) {  // closed by the daemon
          c.closed = true;
          fds[i].fd = -1;
        }
        if (n <= 0) continue;
        if (measuring) c.bytes += static_cast<std::uint64_t>(n);
        c.in.append(buf.data(), static_cast<std::size_t>(n));
        std::size_t at = 0;
        if (!c.upgraded) {
          const auto end = c.in.find("\r\n\r\n");
          if (end == std::string::npos) continue;
          c.upgraded = true;
          at = end + 4;
        }
        for (;;) {  // server frames: FIN+opcode, length (7, 16 or 64 bits), no mask
          if (c.in.size() - at < 2) break;
          const auto* h = reinterpret_cast<const unsigned char*>(c.in.data() + at);
          std::size_t len = h[1] & 0x7f, head = 2;
          if (len == 126) {
            if (c.in.size() - at < 4) break;
            len = (std::size_t{h[2]} << 8) | h[3];
            head = 4;
          } else if (len == 127) {
            if (c.in.size() - at < 10) break;
            len = 0;
            for (int k = 0; k < 8; ++k) len = (len << 8) | h[2 + k];
            head = 10;
          }
          if (c.in.size() - at < head + len) break;
          const int opcode = h[0] & 0x0f;
          const bool fin = h[0] & 0x80;
          if (opcode == 1 || opcode == 0) {  // text, or its continuation
            c.message.append(c.in, at + head, len);
            if (fin) {
              on_message(c, c.message, now_s);
              c.message.clear();
            }
          } else if (opcode == 9 && len <= 125) {
            // A ping: the pong, masked (mask 0), with its payload. Unanswered, the daemon's
            // idle timeout (Beast's, 300 s, pinging at half) closed every subscriber at 5 min.
            std::string pong{static_cast<char>(0x8a), static_cast<char>(0x80 | len)};
            pong.append(4, '\0').append(c.in, at + head, len);
            write_all(c.fd, pong);
          }
          at += head + len;
        }
        c.in.erase(0, at);
      }
    }
    for (auto& c : clients) ::close(c.fd);
  }
};

/// The bench's arena: the embedded rink with one skater per phone and one decoder per loop.
nlohmann::json make_config(const options& o, const std::string& base_json, const fs::path& dir,
                           const nlohmann::json& decoder_ports) {
  auto cfg = nlohmann::json::parse(base_json);
  cfg["skaters"] = nlohmann::json::array();
  for (int i = 0; i < o.phones; ++i) {
    const std::string n = std::to_string(i);  // (g++ 12 warns falsely on "k" + to_string)
    cfg["skaters"].push_back({{"id", std::string("k").append(n)},
                              {"name", std::string("Skater ").append(n)},
                              {"transponder", 1000 + i},
                              {"imu_device", std::string("phone-k").append(n)}});
  }
  for (auto& d : cfg["decoders"])
    d["port"] = decoder_ports.is_object() ? decoder_ports.value(d["id"].get<std::string>(), 0) : 0;
  cfg["record_dir"] = (dir / "sessions").string();
  return cfg;
}

template <typename F>
bool wait_for(F ready, double seconds) {
  for (int i = 0; i < static_cast<int>(seconds * 20); ++i) {
    if (ready()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

nlohmann::json read_json(const fs::path& p) {
  std::ifstream in(p);
  return nlohmann::json::parse(in, nullptr, false);
}

}  // namespace

int load_daemon(int argc, char** argv, const std::string& base_config_json) {
  options o;
  const fs::path self = fs::canonical("/proc/self/exe").parent_path();
  o.rinknavd = (self / "rinknavd").string();
  o.sim = (self / "rinknav-sim").string();
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string { return i + 1 < argc ? argv[++i] : ""; };
    if (a == "--daemon") continue;
    if (a == "--phones")
      o.phones = std::atoi(value().c_str());
    else if (a == "--subscribers")
      o.subscribers = std::atoi(value().c_str());
    else if (a == "--rate")
      o.rate_hz = std::atof(value().c_str());
    else if (a == "--seconds")
      o.seconds = std::atof(value().c_str());
    else if (a == "--warmup")
      o.warmup_s = std::atof(value().c_str());
    else if (a == "--csv-every")
      o.csv_every = std::atoi(value().c_str());
    else if (a == "--per-estimate")
      o.frames = false;
    else if (a == "--json")
      o.json = true;
    else if (a == "--rinknavd")
      o.rinknavd = value();
    else if (a == "--sim")
      o.sim = value();
    else {
      std::fprintf(stderr, "rinknav-bench load --daemon: unknown argument %s\n", a.c_str());
      return 2;
    }
  }
  const fs::path dir = fs::temp_directory_path() / ("rinknav-load-" + std::to_string(::getpid()));
  fs::create_directories(dir / "sessions");

  bare_receiver bare;
  bare.start();

  // The sim first (its decoders listen on ports of the kernel's choice), then the daemon
  // dialing them; the phones start once the daemon's port file is there.
  std::ofstream(dir / "sim.json") << make_config(o, base_config_json, dir, nullptr).dump(1);
  std::vector<std::string> sim_args{o.sim,
                                    "--config",
                                    (dir / "sim.json").string(),
                                    "--port-file",
                                    (dir / "sim.ports").string(),
                                    "--imu-port-file",
                                    (dir / "daemon.ports").string(),
                                    "--mirror-imu-port",
                                    std::to_string(bare.port),
                                    "--seed",
                                    "7",
                                    "--start-spacing",
                                    std::to_string(10.0 / std::max(1, o.phones))};
  for (int i = 0; i < o.phones; ++i) {
    // Mostly training at 10–13 m/s, every fifth a race with its standing start; mounts mixed.
    std::string spec = std::string("k").append(std::to_string(i));  // (g++ 12 warns falsely on "k" + ...)
    spec.append("=").append(i % 5 == 4 ? "race" : "training").append(i % 2 ? ":arm:" : ":back:");
    spec.append(std::to_string(10.0 + (i % 7) * 0.5));
    if (o.csv_every > 0 && i % o.csv_every == o.csv_every - 1) spec += ":csv";
    sim_args.push_back("--skater");
    sim_args.push_back(spec);
  }
  const pid_t sim = spawn(sim_args, (dir / "sim.log").string());
  nlohmann::json sim_ports;
  if (sim < 0 || !wait_for(
                     [&] {
                       sim_ports = read_json(dir / "sim.ports");
                       return !sim_ports.is_discarded() && sim_ports.contains("decoders");
                     },
                     10)) {
    std::fprintf(stderr, "rinknav-bench: %s did not start (see %s)\n", o.sim.c_str(), (dir / "sim.log").c_str());
    stop(sim);
    stop(bare.pid);
    return 1;
  }
  std::ofstream(dir / "daemon.json") << make_config(o, base_config_json, dir, sim_ports["decoders"]).dump(1);
  const pid_t daemon = spawn({o.rinknavd, "--config", (dir / "daemon.json").string(), "--port-file",
                              (dir / "daemon.ports.tmp").string(), "--log-level", "warn"},
                             (dir / "daemon.log").string());
  nlohmann::json ports;
  const bool up = daemon > 0 && wait_for(
                                    [&] {
                                      ports = read_json(dir / "daemon.ports.tmp");
                                      return !ports.is_discarded() && ports.contains("imu_udp");
                                    },
                                    10);
  auto cleanup = [&] {
    stop(sim);
    stop(daemon);
    stop(bare.pid);
  };
  if (!up) {
    std::fprintf(stderr, "rinknav-bench: %s did not start (see %s)\n", o.rinknavd.c_str(),
                 (dir / "daemon.log").c_str());
    cleanup();
    return 1;
  }
  const auto http_port = ports["http"].get<std::uint16_t>();
  const auto imu_port = ports["imu_udp"].get<std::uint16_t>();
  subscribers subs;
  nlohmann::json sub = {{"type", "subscribe"}, {"skaters", "*"}, {"rate_hz", o.rate_hz}};
  if (o.frames) sub["frames"] = true;
  if (!subs.connect(o.subscribers, http_port, sub.dump())) {
    std::fprintf(stderr, "rinknav-bench: cannot connect subscribers to port %u\n", http_port);
    cleanup();
    return 1;
  }
  std::thread reader([&] { subs.run(); });
  fs::rename(dir / "daemon.ports.tmp", dir / "daemon.ports");  // now the phones may start

  std::this_thread::sleep_for(std::chrono::duration<double>(o.warmup_s));
  const auto m0 = scrape(http_port);
  const auto d0 = usage_of(daemon), b0 = usage_of(bare.pid), s0 = usage_of(sim);
  const double wait0 = run_queue_wait_s(daemon);
  const auto machine0 = machine_now();
  const auto bare_waits0 = bare.waits_now();
  bare.take_max_wait_s();
  const auto bare0 = bare.datagrams(), kd0 = kernel_drops(imu_port), kb0 = kernel_drops(bare.port);
  std::vector<std::uint64_t> msgs0, est0, bytes0;
  subs.measuring = true;
  const double t0 = wall_s();
  std::this_thread::sleep_for(std::chrono::duration<double>(o.seconds));
  subs.measuring = false;
  const double elapsed = wall_s() - t0;
  const auto m1 = scrape(http_port);
  const auto d1 = usage_of(daemon), b1 = usage_of(bare.pid), s1 = usage_of(sim);
  const double wait1 = run_queue_wait_s(daemon);
  const auto machine1 = machine_now();
  const auto bare_waits1 = bare.waits_now();
  const double bare_max_s = bare.take_max_wait_s();
  const auto bare1 = bare.datagrams(), kd1 = kernel_drops(imu_port), kb1 = kernel_drops(bare.port);
  subs.done = true;
  reader.join();
  cleanup();

  const double offered = static_cast<double>(bare1 - bare0 + (kb1 - kb0));
  // Datagrams the daemon took: its counter, or for a daemon before it (scripts/bench-compare)
  // the samples it fused, dropped or rejected (one a datagram here).
  const auto taken = [](const std::map<std::string, double>& m) {
    if (m.count("rinknav_udp_datagrams_total")) return m.at("rinknav_udp_datagrams_total");
    double n = 0;
    for (const auto& [k, v] : m)
      if (k.rfind("rinknav_imu_samples_total{", 0) == 0 || k.rfind("rinknav_imu_samples_dropped_total{", 0) == 0 ||
          k.rfind("rinknav_rejected_total{port=\"imu_udp\"", 0) == 0)
        n += v;
    return n;
  };
  const double processed = taken(m1) - taken(m0);
  const double daemon_us = 1e6 * (d1.cpu_s - d0.cpu_s) / std::max(1.0, processed);
  const double bare_us = 1e6 * (b1.cpu_s - b0.cpu_s) / std::max(1.0, static_cast<double>(bare1 - bare0));
  const double sim_us = 1e6 * (s1.cpu_s - s0.cpu_s) / std::max(1.0, offered);
  // The hub's thread ready to run but not running, and how busy the machine was meanwhile.
  const double run_wait_share = (wait1 - wait0) / elapsed;
  const double machine_busy_share = (machine1.busy - machine0.busy) / std::max(1.0, machine1.total - machine0.total);
  const double p50 = histogram_quantile(m0, m1, "rinknav_ingest_to_publish_seconds", 0.5);
  const double p99 = histogram_quantile(m0, m1, "rinknav_ingest_to_publish_seconds", 0.99);
  // The target's bound (issue #19: p99 <= 2 ms): how many are within it, which the p99's bucket
  // (2–5 ms) does not say.
  const double within_2ms = histogram_share_within(m0, m1, "rinknav_ingest_to_publish_seconds", 2e-3);
  const double max_s = get(m1, "rinknav_ingest_to_publish_seconds_max");  // since the start: the warm-up's too
  // The window's largest, to its bucket's bound (the gauge above cannot be taken apart).
  const double window_max_le_s = histogram_quantile(m0, m1, "rinknav_ingest_to_publish_seconds", 1.0);
  // The bare receiver's wait in its socket, from the same kernel timestamps: the floor under
  // the daemon's latency that the machine (the sender, the subscribers, the scheduler) sets.
  const double bare_p50 = bare_receiver::quantile(bare_waits0, bare_waits1, 0.5);
  const double bare_p99 = bare_receiver::quantile(bare_waits0, bare_waits1, 0.99);
  const double bare_within_2ms = bare_receiver::share_within(bare_waits0, bare_waits1, 2e-3);
  std::uint64_t estimates = 0, messages = 0, events = 0, bytes = 0;
  int connected_at_end = 0;
  for (const auto& c : subs.clients)
    estimates += c.estimates, messages += c.messages, events += c.events, bytes += c.bytes,
        connected_at_end += !c.closed;
  std::sort(subs.ages_s.begin(), subs.ages_s.end());
  const auto age = [&](double q) {
    return subs.ages_s.empty() ? -1.0 : subs.ages_s[static_cast<std::size_t>(q * (subs.ages_s.size() - 1))];
  };
  std::map<std::string, double> dropped;
  for (const auto& [k, v] : m1)
    if (k.rfind("rinknav_imu_samples_dropped_total", 0) == 0 && v - get(m0, k) > 0) dropped[k] = v - get(m0, k);

  if (o.json) {
    nlohmann::json j = {{"phones", o.phones},
                        {"subscribers", o.subscribers},
                        {"offered_per_s", offered / elapsed},
                        {"processed_per_s", processed / elapsed},
                        {"kernel_drops", kd1 - kd0},
                        {"daemon_us_per_datagram", daemon_us},
                        {"bare_us_per_datagram", bare_us},
                        {"ratio", daemon_us / bare_us},
                        {"ingest_to_publish_p50_s", p50},
                        {"ingest_to_publish_p99_s", p99},
                        {"ingest_to_publish_within_2ms_share", within_2ms},
                        {"ingest_to_publish_max_s", max_s},
                        {"ingest_to_publish_window_max_le_s", window_max_le_s},
                        {"bare_wait_p50_s", bare_p50},
                        {"bare_wait_p99_s", bare_p99},
                        {"bare_wait_within_2ms_share", bare_within_2ms},
                        {"bare_wait_max_s", bare_max_s},
                        {"subscriber_messages", messages},
                        {"subscriber_estimates", estimates},
                        {"subscriber_events", events},
                        {"subscribers_connected_at_end", connected_at_end},
                        {"frames", subs.estimate_frames},
                        {"estimate_age_p50_s", age(0.5)},
                        {"estimate_age_p99_s", age(0.99)},
                        {"run_queue_wait_share", run_wait_share},
                        {"machine_busy_share", machine_busy_share},
                        {"rss_start_mb", d0.rss_mb},
                        {"rss_end_mb", d1.rss_mb}};
    std::printf("%s\n", j.dump().c_str());
    fs::remove_all(dir);  // its recording is hundreds of MB
    return 0;
  }
  const auto ms = [](double s) { return s < 0 ? std::string("n/a") : std::to_string(s * 1e3).substr(0, 6) + " ms"; };
  std::printf(
      "load --daemon: %d phones x 100 Hz (every %d. CSV), decoders per loop, %d subscribers at %.0f Hz (%s),\n"
      "  %.0f s measured after %.0f s (%s)\n",
      o.phones, o.csv_every, o.subscribers, o.rate_hz, o.frames ? "frames" : "one message per estimate", elapsed,
      o.warmup_s, o.rinknavd.c_str());
  std::printf("  offered %.0f datagrams/s, processed %.0f/s (%.2f %%); dropped by the kernel: daemon %llu, bare %llu\n",
              offered / elapsed, processed / elapsed, 100.0 * processed / std::max(1.0, offered),
              static_cast<unsigned long long>(kd1 - kd0), static_cast<unsigned long long>(kb1 - kb0));
  for (const auto& [k, v] : dropped) std::printf("  %s %.0f\n", k.c_str(), v);
  std::printf("  daemon CPU %.2f us a datagram (user+system, /proc); bare recvmmsg receiver %.2f us: %.1fx\n",
              daemon_us, bare_us, daemon_us / bare_us);
  std::printf(
      "  ingest-to-publish (kernel receipt to published, daemon histogram): p50 <= %s, p99 <= %s, max <= %s\n"
      "  in the window (%s since the daemon started, its warm-up included); %.2f %% within 2 ms\n",
      ms(p50).c_str(), ms(p99).c_str(), ms(window_max_le_s).c_str(), ms(max_s).c_str(), 100.0 * within_2ms);
  std::printf(
      "  the bare receiver's wait in its socket (kernel receipt to read, what the machine adds): p50 <= %s,\n"
      "  p99 <= %s, max %s; %.2f %% within 2 ms\n",
      ms(bare_p50).c_str(), ms(bare_p99).c_str(), ms(bare_max_s).c_str(), 100.0 * bare_within_2ms);
  std::printf(
      "  the daemon's thread waited for a CPU %.1f %% of the time (/proc schedstat); the machine was %.0f %% busy "
      "(all %u CPUs)\n",
      100.0 * run_wait_share, 100.0 * machine_busy_share, std::thread::hardware_concurrency());
  std::printf(
      "  subscribers: %.0f messages/s, %.0f estimates/s and %.0f events/s each, %.1f MB/s in all; estimate age at "
      "the client\n  (receipt minus the estimate's t, phone Wi-Fi delay included) p50 %s, p99 %s, max %s\n",
      static_cast<double>(messages) / elapsed / std::max(1, o.subscribers),
      static_cast<double>(estimates) / elapsed / std::max(1, o.subscribers),
      static_cast<double>(events) / elapsed / std::max(1, o.subscribers), static_cast<double>(bytes) / elapsed / 1e6,
      ms(age(0.5)).c_str(), ms(age(0.99)).c_str(), ms(age(1.0)).c_str());
  std::printf("  (%llu frames, %llu single estimates); subscribers connected at the end: %d of %d%s\n",
              static_cast<unsigned long long>(subs.estimate_frames),
              static_cast<unsigned long long>(subs.single_estimates), connected_at_end, o.subscribers,
              connected_at_end < o.subscribers ? " (closed by the daemon)" : "");
  std::printf(
      "  daemon resident memory %.1f MB -> %.1f MB; sender %.2f us a datagram (not the limit under 1 core: "
      "%.0f %%)\n",
      d0.rss_mb, d1.rss_mb, sim_us, 100.0 * (s1.cpu_s - s0.cpu_s) / elapsed);
  fs::remove_all(dir);
  return 0;
}

}  // namespace rinknav::bench
