// libFuzzer target: the dashboard's static path resolver on arbitrary request targets, over a
// small tree with a file, a folder, a dotfile, a dot-folder and symbolic links out of it.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>

#include "server/net/static_files.hpp"

namespace fs = std::filesystem;

namespace {
std::string make_root() {
  const auto base = fs::temp_directory_path() / ("rinknav-fuzz-static-" + std::to_string(::getpid()));
  const auto root = base / "www";
  fs::create_directories(root / "js");
  fs::create_directories(root / ".git");
  std::ofstream(root / "index.html") << "<p>";
  std::ofstream(root / "js" / "app.js") << "1";
  std::ofstream(root / ".env") << "secret";
  std::ofstream(root / ".git" / "config") << "secret";
  std::ofstream(base / "outside.txt") << "secret";
  std::error_code ec;
  fs::create_symlink(base / "outside.txt", root / "link.txt", ec);
  fs::create_directory_symlink(base, root / "up", ec);
  return root.string();
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::string root = make_root();
  const std::string_view target(reinterpret_cast<const char*>(data), size);
  (void)rinknav::net::mime_type(target);
  (void)rinknav::net::url_decode(target);
  if (const auto file = rinknav::net::resolve_static(root, target)) {
    const auto rel = file->lexically_relative(root);
    if (rel.empty() || *rel.begin() == "..") std::abort();  // left the root
    for (const auto& part : rel)
      if (part.string().front() == '.') std::abort();  // a dotfile or dot-folder
    std::error_code ec;
    if (fs::weakly_canonical(*file, ec).string().rfind(fs::canonical(root).string() + "/", 0) != 0)
      std::abort();  // through a link
  }
  return 0;
}
