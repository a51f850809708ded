// shared/subprocess.h on real child processes: output to files, and the bounded wait that
// escalates to SIGTERM and SIGKILL.
#include "shared/subprocess.h"

#include <gtest/gtest.h>
#include <signal.h>

#include "tests/e2e/process.h"

namespace vabs {
namespace {

using std::chrono::milliseconds;

SpawnSpec Shell(const std::string& script, const std::string& out, const std::string& err) {
  SpawnSpec spec;
  spec.exe = "/bin/sh";
  spec.argv = {"sh", "-c", script};
  spec.stdout_path = out;
  spec.stderr_path = err;
  return spec;
}

TEST(Subprocess, SendsOutputToFilesAndGivesTheExitCode) {
  testing::TempDir dir;
  auto pid = Spawn(Shell("echo out; echo err >&2; exit 3", dir / "out", dir / "err"));
  ASSERT_TRUE(pid.ok()) << pid.status().ToString();
  std::vector<pid_t> pids = {*pid};
  EXPECT_EQ(WaitWithGrace(pids, milliseconds(5000), milliseconds(1000)), std::vector<int>{3});
  EXPECT_EQ(pids[0], -1);
  EXPECT_EQ(testing::Slurp(dir / "out"), "out\n");
  EXPECT_EQ(testing::Slurp(dir / "err"), "err\n");
  // One file for both, appended to.
  auto both = Spawn(Shell("echo a; echo b >&2", dir / "out", dir / "out"));
  ASSERT_TRUE(both.ok());
  pids = {*both};
  WaitWithGrace(pids, milliseconds(5000), milliseconds(1000));
  EXPECT_EQ(testing::Slurp(dir / "out"), "out\na\nb\n");
}

TEST(Subprocess, AChildThatOutlivesItsGraceGetsSigtermThenSigkill) {
  testing::TempDir dir;
  auto polite = Spawn(Shell("sleep 30", dir / "1", dir / "1"));
  auto stubborn = Spawn(Shell("trap '' TERM; while :; do sleep 0.05; done", dir / "2", dir / "2"));
  ASSERT_TRUE(polite.ok() && stubborn.ok());
  std::this_thread::sleep_for(milliseconds(100));  // the trap is set
  std::vector<pid_t> pids = {*polite, *stubborn};
  std::vector<std::pair<size_t, int>> signals;
  const auto codes = WaitWithGrace(pids, milliseconds(100), milliseconds(200),
                                   [&](size_t i, pid_t, int sig, milliseconds) {
                                     signals.push_back({i, sig});
                                   });
  EXPECT_EQ(codes, (std::vector<int>{128 + SIGTERM, 128 + SIGKILL}));
  EXPECT_EQ(signals,
            (std::vector<std::pair<size_t, int>>{{0, SIGTERM}, {1, SIGTERM}, {1, SIGKILL}}));
  EXPECT_EQ(pids, (std::vector<pid_t>{-1, -1}));
}

TEST(Subprocess, AProgramThatCannotStartIsUnavailable) {
  SpawnSpec spec;
  spec.exe = "/nonexistent/program";
  spec.argv = {"program"};
  auto pid = Spawn(spec);
  // posix_spawn may report the failed exec as a child that exits 127 instead.
  if (pid.ok()) {
    std::vector<pid_t> pids = {*pid};
    EXPECT_EQ(WaitWithGrace(pids, milliseconds(5000), milliseconds(1000)), std::vector<int>{127});
  } else {
    EXPECT_EQ(pid.status().code(), StatusCode::kUnavailable);
  }
}

}  // namespace
}  // namespace vabs
