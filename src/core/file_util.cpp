#include "npe_control/core/file_util.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <string>
#include <utility>

namespace npe {
namespace {

std::string notRegular(mode_t mode) {
  const char* type = S_ISDIR(mode)    ? "directory"
                     : S_ISCHR(mode)  ? "character device"
                     : S_ISBLK(mode)  ? "block device"
                     : S_ISFIFO(mode) ? "FIFO"
                     : S_ISSOCK(mode) ? "socket"
                                      : "unknown file type";
  return std::string("not a regular file (") + type + ")";
}

std::string tooLarge(std::size_t size, std::size_t max_bytes) {
  return "too large (" + std::to_string(size) + " bytes, limit " + std::to_string(max_bytes) + ")";
}

std::string withErrno(const std::string& what) { return what + " (" + std::strerror(errno) + ")"; }

bool fail(std::string* why, const std::string& reason) {
  if (why) *why = reason;
  return false;
}

struct Fd {
  int fd;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

}  // namespace

// Not std::ifstream, with which /dev/zero or /dev/urandom would fill memory, a FIFO would
// block forever and a directory would give a confusing parse error. stat() first (opening a
// device may have side effects), then open with O_NONBLOCK (a FIFO swapped in after the stat
// cannot block the open) and check type and size of the open file with fstat(); the read
// stops past max_bytes if the file grows.
bool readRegularFile(const std::string& path, std::size_t max_bytes, std::string* contents,
                     std::string* why, const char* kind) {
  contents->clear();
  const std::string cannot_open = std::string("cannot open ") + kind;
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return fail(why, withErrno(cannot_open));
  if (!S_ISREG(st.st_mode)) return fail(why, notRegular(st.st_mode));
  const Fd file{::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC)};
  if (file.fd < 0) return fail(why, withErrno(cannot_open));
  if (::fstat(file.fd, &st) != 0) return fail(why, withErrno("read error"));
  if (!S_ISREG(st.st_mode)) return fail(why, notRegular(st.st_mode));
  if (static_cast<std::size_t>(st.st_size) > max_bytes)
    return fail(why, tooLarge(static_cast<std::size_t>(st.st_size), max_bytes));
  std::string data;
  data.reserve(static_cast<std::size_t>(st.st_size));
  char buf[65536];
  for (;;) {
    const ssize_t r = ::read(file.fd, buf, sizeof(buf));
    if (r < 0 && errno == EINTR) continue;
    if (r < 0) return fail(why, withErrno("read error"));
    if (r == 0) break;
    data.append(buf, static_cast<std::size_t>(r));
    if (data.size() > max_bytes) return fail(why, tooLarge(data.size(), max_bytes));
  }
  *contents = std::move(data);
  return true;
}

bool writeFileAtomically(const std::string& path, const std::string& bytes, std::string* error) {
  auto fail = [error](const std::string& msg) {
    if (error) *error = msg;
    return false;
  };
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return fail(tmp + ": cannot create (" + std::strerror(errno) + ")");
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t r = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) {
      const std::string why = std::strerror(errno);
      ::close(fd);
      ::unlink(tmp.c_str());
      return fail(tmp + ": write failed (" + why + ")");
    }
    done += static_cast<std::size_t>(r);
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0) {
    ::unlink(tmp.c_str());
    return fail(tmp + ": fsync/close failed (" + std::strerror(errno) + ")");
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = std::strerror(errno);
    ::unlink(tmp.c_str());
    return fail(path + ": rename failed (" + why + ")");
  }
  // The rename is durable once the folder is.
  const auto slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "." : path.substr(0, slash + 1);
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
  return true;
}

}  // namespace npe
