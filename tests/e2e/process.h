// Test helpers for end-to-end tests: run the real vabs binary as child processes, fresh temp
// folders, read-only looks into a study file.
#pragma once

#include <gtest/gtest.h>
#include <signal.h>
#include <stdlib.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "shared/subprocess.h"

namespace vabs::testing {

// A fresh folder under /tmp, removed at the end of the test.
class TempDir {
 public:
  TempDir() {
    char tmpl[] = "/tmp/vabs-e2e-XXXXXX";
    path_ = mkdtemp(tmpl);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::string& path() const { return path_; }
  std::string operator/(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

inline std::string Slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

inline void WriteText(const std::string& path, const std::string& text) {
  std::ofstream(path) << text;
}

// The vabs binary under test: the build's, or $VABS_TEST_BINARY (e.g. an older build, to see
// a test fail before its fix).
inline const char* VabsBinary() {
  const char* env = std::getenv("VABS_TEST_BINARY");
  return env != nullptr && *env != 0 ? env : VABS_BINARY;
}

// How a child starts, beyond its arguments.
struct SpawnOptions {
  // RLIMIT_FSIZE of the child in bytes (0: this process's): its writes past that size fail
  // with EFBIG (SIGXFSZ is ignored), as on a full disk, with no root needed for a small
  // filesystem. Its stdout and stderr files are held to the limit too.
  rlim_t file_size_limit = 0;
};

// One child process running `vabs ARGS...`, stdout and stderr to files.
class Process {
 public:
  Process(const std::vector<std::string>& args, const std::string& out_path,
          const SpawnOptions& options = {})
      : out_path_(out_path) {
    SpawnSpec spec;
    spec.exe = VabsBinary();
    spec.argv = {VabsBinary()};
    spec.argv.insert(spec.argv.end(), args.begin(), args.end());
    spec.stdout_path = out_path;
    spec.stderr_path = out_path + ".err";
    // The child inherits the limit and the ignored signal; this process has them only
    // during the spawn (tests spawn from one thread).
    rlimit old_limit{};
    struct sigaction old_xfsz = {};
    if (options.file_size_limit > 0) {
      getrlimit(RLIMIT_FSIZE, &old_limit);
      rlimit limit = old_limit;
      limit.rlim_cur = options.file_size_limit;
      setrlimit(RLIMIT_FSIZE, &limit);
      struct sigaction ignore = {};
      ignore.sa_handler = SIG_IGN;
      sigaction(SIGXFSZ, &ignore, &old_xfsz);
    }
    auto pid = Spawn(spec);
    pid_ = pid.ok() ? *pid : -1;
    if (options.file_size_limit > 0) {
      setrlimit(RLIMIT_FSIZE, &old_limit);
      sigaction(SIGXFSZ, &old_xfsz, nullptr);
    }
  }
  ~Process() {
    if (pid_ > 0 && !exited_) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
  }
  pid_t pid() const { return pid_; }
  void Signal(int sig) { ::kill(pid_, sig); }
  // Exit code (128 + signal for a signal), or -1 on timeout.
  int Wait(std::chrono::milliseconds timeout = std::chrono::seconds(60)) {
    if (exited_) return code_;
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      if (const std::optional<int> status = TryWaitStatus(pid_)) {
        exited_ = true;
        code_ = ExitCodeOfWaitStatus(*status);
        return code_;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return -1;
  }
  std::string out() const { return Slurp(out_path_); }
  std::string err() const { return Slurp(out_path_ + ".err"); }

 private:
  std::string out_path_;
  pid_t pid_ = -1;
  bool exited_ = false;
  int code_ = -1;
};

// Polls `pred` every 20 ms until true or the timeout; returns its last value.
template <typename Pred>
bool WaitFor(Pred pred, std::chrono::milliseconds timeout = std::chrono::seconds(30)) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return pred();
}

// Reads the endpoint a coordinator wrote with --endpoint-file.
inline std::string WaitForEndpoint(const std::string& file) {
  std::string ep;
  WaitFor([&] {
    ep = Slurp(file);
    return !ep.empty() && ep.back() == '\n';
  });
  if (!ep.empty() && ep.back() == '\n') ep.pop_back();
  return ep;
}

}  // namespace vabs::testing
