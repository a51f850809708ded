// posix_spawn with redirected output, and the exit / SIGTERM / SIGKILL escalation.
#include "shared/subprocess.h"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>

#include <thread>
#include <utility>

extern char** environ;

namespace vabs {

Result<pid_t> Spawn(const SpawnSpec& spec) {
  std::vector<std::string> args = spec.argv;
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  const int flags = O_WRONLY | O_CREAT | (spec.truncate ? O_TRUNC : O_APPEND);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  if (!spec.stdout_path.empty()) {
    posix_spawn_file_actions_addopen(&actions, 1, spec.stdout_path.c_str(), flags, 0644);
  }
  if (!spec.stderr_path.empty() && spec.stderr_path == spec.stdout_path) {
    posix_spawn_file_actions_adddup2(&actions, 1, 2);
  } else if (!spec.stderr_path.empty()) {
    posix_spawn_file_actions_addopen(&actions, 2, spec.stderr_path.c_str(), flags, 0644);
  }
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, spec.exe.c_str(), &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0) return Status::Unavailable("cannot start a process from " + spec.exe);
  return pid;
}

int ExitCodeOfWaitStatus(int wait_status) {
  return WIFEXITED(wait_status) ? WEXITSTATUS(wait_status) : 128 + WTERMSIG(wait_status);
}

std::optional<int> TryWaitStatus(pid_t pid) {
  int status = 0;
  if (::waitpid(pid, &status, WNOHANG) != pid) return std::nullopt;
  return status;
}

std::vector<int> WaitWithGrace(std::vector<pid_t>& pids, std::chrono::milliseconds exit_grace,
                               std::chrono::milliseconds term_grace,
                               const OnGraceExpired& on_expired) {
  std::vector<int> codes(pids.size(), -1);
  // True once entry i needs no more waiting: reaped now, or not (any longer) a child.
  auto reap = [&](size_t i, bool block) {
    int status = 0;
    const pid_t r = ::waitpid(pids[i], &status, block ? 0 : WNOHANG);
    if (r == pids[i]) codes[i] = ExitCodeOfWaitStatus(status);
    if (r != 0) pids[i] = -1;
    return r != 0;
  };
  for (auto [grace, sig] : {std::pair{exit_grace, SIGTERM}, std::pair{term_grace, SIGKILL}}) {
    // One deadline for the group: n stuck children cost one grace, not n.
    const auto deadline = std::chrono::steady_clock::now() + grace;
    for (size_t i = 0; i < pids.size(); ++i) {
      if (pids[i] <= 0) continue;
      while (!reap(i, false)) {
        if (std::chrono::steady_clock::now() >= deadline) {
          if (on_expired) on_expired(i, pids[i], sig, grace);
          ::kill(pids[i], sig);
          break;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
    }
  }
  for (size_t i = 0; i < pids.size(); ++i) {
    if (pids[i] > 0) reap(i, true);
  }
  return codes;
}

}  // namespace vabs
