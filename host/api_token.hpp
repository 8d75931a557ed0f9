// The token a TCP client of the daemon's API must present first (docs/api.md): where it comes
// from (the environment, a file the operator names, or one the daemon generates, mode 0600)
// and how a client finds the same one.
#pragma once

#include <filesystem>
#include <optional>
#include <string>

namespace trunnion::host {

// The environment variable that, when set and not empty, holds the token on both sides.
inline constexpr const char* api_token_env = "TRUNNION_API_TOKEN";

// STATE_DIR/api_token: the file the daemon generates the token into when none is given.
std::filesystem::path default_token_file(const std::filesystem::path& state_dir);

// 32 random bytes from the kernel, as 64 hex digits.
std::string generate_token();

// The daemon's token: $TRUNNION_API_TOKEN; else `file`'s first line when `file` is given (it
// must exist); else the first line of `generated` if it exists, or a new token written there
// (created 0600, never readable by others). `source` says which, for the log. nullopt with
// `error` when a given file cannot be read or is empty, or `generated` cannot be written.
std::optional<std::string> daemon_token(const std::optional<std::filesystem::path>& file,
                                        const std::filesystem::path& generated, std::string& source,
                                        std::string& error);

// A client's token: $TRUNNION_API_TOKEN, else `file`'s first line. nullopt with `error`.
std::optional<std::string> client_token(const std::filesystem::path& file, std::string& error);

}  // namespace trunnion::host
