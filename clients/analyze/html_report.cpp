#include "clients/analyze/html_report.hpp"

#include "clients/analyze/embedded_files.hpp"

namespace rinknav::analyze {

namespace {
bool replace_once(std::string& text, const std::string& what, std::string_view with) {
  const auto at = text.find(what);
  if (at == std::string::npos) return false;
  text.replace(at, what.size(), with);
  return true;
}
}  // namespace

std::optional<std::string> self_contained_html(std::string_view review_json, std::string& err) {
  std::string page;
  for (const auto& f : embedded_files())
    if (f.name == "review.html") page = std::string(f.bytes);
  if (page.empty()) {
    err = "review.html is not compiled in";
    return std::nullopt;
  }
  for (const auto& f : embedded_files()) {
    const std::string name(f.name);
    if (name == "review.html") continue;
    // Inside a <script> or <style> only "</" could end it early; none of ours has it.
    if (f.bytes.find("</script") != std::string_view::npos || f.bytes.find("</style") != std::string_view::npos) {
      err = name + " holds a closing tag and cannot be inlined";
      return std::nullopt;
    }
    const bool css = name.ends_with(".css");
    const std::string tag =
        css ? "<link rel=\"stylesheet\" href=\"" + name + "\">" : "<script src=\"" + name + "\"></script>";
    const std::string inlined =
        (css ? "<style>\n" : "<script>\n") + std::string(f.bytes) + (css ? "</style>" : "</script>");
    if (!replace_once(page, tag, inlined)) {
      err = "review.html does not load " + name + " as " + tag;
      return std::nullopt;
    }
  }
  // The review as data, read by review.js instead of fetching /api. In JSON "<" appears only
  // inside strings, where "<\/" means the same and cannot close the script element.
  std::string data;
  for (std::size_t i = 0; i < review_json.size(); ++i) {
    data += review_json[i];
    if (review_json[i] == '<' && i + 1 < review_json.size() && review_json[i + 1] == '/') data += '\\';
  }
  const std::string marker = "<!-- review data -->";
  if (!replace_once(page, marker, "<script id=\"review-data\" type=\"application/json\">" + data + "</script>")) {
    err = "review.html has no " + marker;
    return std::nullopt;
  }
  return page;
}

}  // namespace rinknav::analyze
