#pragma once
/// One self-contained review page: the page's own HTML with its scripts and styles inlined
/// (uPlot too) and the review's JSON in it, to mail to a skater and open without network.
#include <optional>
#include <string>
#include <string_view>

namespace rinknav::analyze {

/// Nullopt with err set if the compiled-in page does not have the tags it should (a build bug).
std::optional<std::string> self_contained_html(std::string_view review_json, std::string& err);

}  // namespace rinknav::analyze
