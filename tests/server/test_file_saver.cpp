// The decoders' memory is saved on a thread of its own (its fsync off the network thread):
// saves done in the order asked, each told how it went, none lost when the saver goes.
#include "server/core/file_saver.hpp"

#include <catch2/catch.hpp>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

using rinknav::core::file_saver;
namespace fs = std::filesystem;

namespace {
std::string read_all(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}
}  // namespace

TEST_CASE("file_saver: saves in the order asked, each reported, the last one kept", "[server][saver]") {
  const auto dir = fs::temp_directory_path() / "rinknav-file-saver";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const auto path = (dir / "memory.json").string();
  std::mutex m;
  std::vector<std::string> reports;
  {
    file_saver saver;
    // GIVEN three versions of a file and one save into a folder that is not there
    for (int v = 1; v <= 3; ++v)
      saver.save(path, "version " + std::to_string(v) + "\n", [&, v](bool ok) {
        std::lock_guard lock(m);
        reports.push_back(std::to_string(v) + (ok ? " ok" : " failed"));
      });
    saver.save((dir / "no-such-folder" / "x.json").string(), "x", [&](bool ok) {
      std::lock_guard lock(m);
      reports.push_back(ok ? "missing ok" : "missing failed");
    });
    // WHEN every save is done
    saver.wait_idle();
    // THEN each was reported in turn, the file holds the last version, nothing is left beside it
    std::lock_guard lock(m);
    CHECK(reports == std::vector<std::string>{"1 ok", "2 ok", "3 ok", "missing failed"});
    CHECK(read_all(path) == "version 3\n");
    CHECK_FALSE(fs::exists(path + ".tmp"));
  }
  // AND a save asked for while another is under way (a slow disk), just before the saver goes,
  // is still done
  {
    file_saver saver;
    saver.save((dir / "slow.json").string(), "slow\n",
               [](bool) { std::this_thread::sleep_for(std::chrono::milliseconds(200)); });
    std::this_thread::sleep_for(std::chrono::milliseconds(50));  // the slow one under way
    saver.save(path, "at the end\n", nullptr);
  }
  CHECK(read_all(path) == "at the end\n");
  fs::remove_all(dir);
}
