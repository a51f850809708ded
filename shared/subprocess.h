// Child processes for the commands that run others (local workers, benchmarks) and for the
// end-to-end tests: spawn with stdout / stderr sent to files, and wait with a bounded grace
// that ends in SIGTERM, then SIGKILL, so a stuck child never hangs its parent.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "shared/status.h"

namespace vabs {

// The path that starts this very binary again (`vabs` spawning `vabs worker`).
inline constexpr char kSelfExe[] = "/proc/self/exe";

// How to start a child.
struct SpawnSpec {
  std::string exe;                // the program's path (kSelfExe for this binary)
  std::vector<std::string> argv;  // argv[0] included
  // Files for the child's stdout and stderr, opened for appending (or truncated when
  // `truncate`); empty: the parent's. stderr_path == stdout_path sends both to one file.
  std::string stdout_path;
  std::string stderr_path;
  bool truncate = false;
};

// Starts the child; Unavailable (naming the program) if posix_spawn fails. The caller reaps
// the pid (TryWaitStatus, WaitWithGrace, or waitpid).
Result<pid_t> Spawn(const SpawnSpec& spec);

// The exit code of a waitpid status: the exit status, or 128 + the signal that ended it.
int ExitCodeOfWaitStatus(int wait_status);

// Reaps `pid` if it has exited: its waitpid status, or nullopt while it runs (or if it is not
// a child of this process).
std::optional<int> TryWaitStatus(pid_t pid);

// Called before a child that outlived its grace gets `signal`: which child (an index into the
// pids), its pid, and how long it was waited for.
using OnGraceExpired =
    std::function<void(size_t index, pid_t pid, int signal, std::chrono::milliseconds waited)>;

// Waits for every child in `pids` (entries <= 0 are skipped): up to `exit_grace` in all, then
// SIGTERM to those still running and up to `term_grace` more, then SIGKILL and a blocking
// wait. Each entry is set to -1 once reaped. Returns the exit codes in the order of `pids`
// (ExitCodeOfWaitStatus; -1 for an entry that was skipped or not a child).
std::vector<int> WaitWithGrace(std::vector<pid_t>& pids, std::chrono::milliseconds exit_grace,
                               std::chrono::milliseconds term_grace,
                               const OnGraceExpired& on_expired = {});

}  // namespace vabs
