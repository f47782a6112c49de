/// @file file_util.h
/// The one file reader of every loader (settings, URDF, scenarios, table files, QP files):
/// only regular files of bounded size are read, so that a path naming a device, a FIFO or
/// a directory is refused at once with a reason instead of hanging or filling memory.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace npe {

/// Cap for text files a person writes (YAML settings and scenarios, URDF) [bytes].
constexpr std::size_t kMaxTextFileBytes = 16u << 20;  // 16 MiB

/// Reads the whole regular file `path` (following symlinks) into *contents, at most
/// `max_bytes` bytes. Returns false with a one-line reason in *why, without the path:
/// "not a regular file (character device)" (also directory, block device, FIFO, socket),
/// "too large (N bytes, limit M)", "cannot open <kind> (<strerror>)", "read error
/// (<strerror>)". `kind` names the file in the open error ("file", "URDF file", ...).
/// Never opens a non-regular file; never blocks on a FIFO swapped in after the check.
/// Setup time only (allocates, blocking I/O); thread-safe.
bool readRegularFile(const std::string& path, std::size_t max_bytes, std::string* contents,
                     std::string* why, const char* kind = "file");

/// Replaces `path` with `bytes` atomically: "<path>.tmp.<pid>" in the same folder, write,
/// fsync, rename over `path`, fsync the folder. False with a one-line reason (naming the
/// file) in *error; `path` is then untouched and the temporary file removed. Not real-time
/// (blocking I/O); thread-safe for distinct paths.
bool writeFileAtomically(const std::string& path, const std::string& bytes, std::string* error);

/// FNV-1a 64-bit hash of `size` bytes, continuing from `h`: the checksum of the binary
/// files (table file, query log) and the table signature.
inline std::uint64_t fnv1a(const void* data, std::size_t size,
                           std::uint64_t h = 1469598103934665603ull) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < size; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}

}  // namespace npe
