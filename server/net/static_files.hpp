#pragma once
/// The dashboard's static files: which file a request target names, and its type. No
/// sockets and no Beast, so the path resolver can be fuzzed and tested on its own.
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>

namespace rinknav::net {

/// Content-Type by file extension ("application/octet-stream" for anything unknown).
std::string_view mime_type(std::string_view path);

/// Percent-decodes a URL path; nullopt if malformed or if it decodes to a NUL.
std::optional<std::string> url_decode(std::string_view in);

/// Maps a request target to a regular file under root, or nullopt: nothing that leaves it,
/// no dotfile or dot-folder, no symbolic link on the way (a link could point anywhere), no
/// segment longer than a file name can be. Never throws.
std::optional<std::filesystem::path> resolve_static(const std::string& root, std::string_view target);

}  // namespace rinknav::net
