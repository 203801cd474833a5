#include "server/net/static_files.hpp"

#include <sstream>

namespace rinknav::net {

namespace {
/// A path segment longer than this is no file of ours (NAME_MAX; longer ones threw).
constexpr std::size_t max_segment_bytes = 255;
}  // namespace

std::string_view mime_type(std::string_view path) {
  auto ext =
      path.substr(std::min(path.size(), path.rfind('.') == std::string_view::npos ? path.size() : path.rfind('.')));
  if (ext == ".html" || ext == ".htm") return "text/html; charset=utf-8";
  if (ext == ".css") return "text/css; charset=utf-8";
  if (ext == ".js" || ext == ".mjs") return "application/javascript; charset=utf-8";
  if (ext == ".json") return "application/json";
  if (ext == ".svg") return "image/svg+xml";
  if (ext == ".png") return "image/png";
  if (ext == ".ico") return "image/x-icon";
  if (ext == ".txt" || ext == ".md") return "text/plain; charset=utf-8";
  return "application/octet-stream";
}

std::optional<std::string> url_decode(std::string_view in) {
  std::string out;
  for (std::size_t i = 0; i < in.size(); ++i) {
    if (in[i] == '%') {
      auto hex = [](char c) {
        return std::isxdigit(static_cast<unsigned char>(c))
                   ? (std::isdigit(static_cast<unsigned char>(c)) ? c - '0' : (c | 0x20) - 'a' + 10)
                   : -1;
      };
      if (i + 2 >= in.size()) return std::nullopt;
      const int a = hex(in[i + 1]), b = hex(in[i + 2]);
      if (a < 0 || b < 0) return std::nullopt;
      const char c = static_cast<char>(a << 4 | b);
      if (c == '\0') return std::nullopt;
      out.push_back(c);
      i += 2;
    } else {
      out.push_back(in[i]);
    }
  }
  return out;
}

std::optional<std::filesystem::path> resolve_static(const std::string& root, std::string_view target) {
  if (auto q = target.find('?'); q != std::string_view::npos) target = target.substr(0, q);
  auto path = url_decode(target);
  if (!path || path->empty() || path->front() != '/') return std::nullopt;
  if (path->find('\\') != std::string::npos) return std::nullopt;
  // "//x" would be absolute.
  if (path->find("//") != std::string::npos) return std::nullopt;
  if (path->back() == '/') *path += "index.html";
  // No segment may start with a dot (also after decoding: "%2e%2e"): "..", ".", ".git".
  std::stringstream segments(path->substr(1));
  std::string seg;
  std::filesystem::path file(root);
  std::error_code ec;
  while (std::getline(segments, seg, '/')) {
    if (seg.empty() || seg.front() == '.' || seg.size() > max_segment_bytes) return std::nullopt;
    file /= seg;
    if (std::filesystem::symlink_status(file, ec).type() == std::filesystem::file_type::symlink) return std::nullopt;
  }
  if (!std::filesystem::is_regular_file(file, ec)) return std::nullopt;
  return file;
}

}  // namespace rinknav::net
