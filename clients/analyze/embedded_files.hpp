#pragma once
/// The review page's files (clients/dashboard), compiled in by embed_files.cmake so that a
/// report written by rinknav-analyze --html is one file that works without network.
#include <string_view>
#include <vector>

namespace rinknav::analyze {

struct embedded_file {
  std::string_view name;  ///< relative to clients/dashboard, e.g. "review.js"
  std::string_view bytes;
};
const std::vector<embedded_file>& embedded_files();

}  // namespace rinknav::analyze
