// The fault test that stays: a study of 99 short sleep jobs, two workers, kill -9 of
// a random worker about every second (restarted at once, same id; each connected first) and of the
// coordinator three times (restarted on the same file and address). Every job must end done with
// exactly one accepted result, none failed, and a restart must not count as a failure.
#include <gtest/gtest.h>

#include <optional>
#include <random>

#include "tests/e2e/study_db.h"

namespace vabs::testing {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;

// 1 collect + 14 train_policy + 14 x 3 densities x 2 repetitions evaluate = 99 jobs of 100 ms.
std::string KillStudy() {
  return "name: \"killschedule\"\nseed: 11\n"
         "collect { town: \"Town01\" weathers: [1, 3] control_frames: 100 }\n"
         "evaluate { town: \"Town02\" weathers: [10, 14] routes: 5 repetitions: 2 }\n"
         "densities: [EMPTY, REGULAR, DENSE]\n"
         "training_seeds: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14]\n"
         "policy { iterations: 10 batch: 4 }\n"
         "variant { name: \"rgb\" rgb {} }\n"
         "synthetic { kind: SLEEP sleep_ms: 100 }\n"
         "retry { max_attempts: 50 }\n";
}

TEST(KillSchedule, EveryJobDoneOnceDespiteKilledWorkersAndCoordinators) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, KillStudy());
  const std::string db = dir / "study.db";
  const unsigned seed = std::random_device{}();
  std::mt19937 rng(seed);
  SCOPED_TRACE("kill schedule seed " + std::to_string(seed));

  int coordinator_runs = 0;
  auto start_coordinator = [&](const std::string& bind) {
    ++coordinator_runs;
    const std::string n = std::to_string(coordinator_runs);
    std::remove((dir / "ep").c_str());
    return std::make_unique<Process>(
        std::vector<std::string>{"coordinator", spec, "--db", db, "--bind", bind, "--endpoint-file",
                                 dir / "ep", "--resume-grace-ms", "5000", "--heartbeat-ms", "500",
                                 "--liveness", "4",
                                 // the last run tells a worker restarted just then that it is over
                                 "--linger", "3"},
        dir / ("coordinator" + n + ".out"));
  };
  auto coordinator = start_coordinator("tcp://127.0.0.1:*");
  const std::string ep = WaitForEndpoint(dir / "ep");
  ASSERT_FALSE(ep.empty()) << coordinator->err();

  int worker_runs = 0;
  auto start_worker = [&](int slot) {
    ++worker_runs;
    return std::make_unique<Process>(
        std::vector<std::string>{"worker", "--connect", ep, "--id", "w" + std::to_string(slot),
                                 "--reconnect-max-ms", "1000", "--give-up-after", "60",
                                 // 2 s liveness: a loaded machine delays heartbeats
                                 "--heartbeat-ms", "500", "--liveness", "4"},
        dir / ("worker" + std::to_string(slot) + "-" + std::to_string(worker_runs) + ".out"));
  };
  std::unique_ptr<Process> workers[2] = {start_worker(0), start_worker(1)};
  // A worker is killed only once it has been connected for 1.5 s, so it gets to run a job even
  // where a process start takes seconds (a loaded machine: CI runs this beside the torch
  // tests); otherwise every second or so. Counting from the process start instead let a worker
  // that took over a second to start be killed the moment it connected, holding the first job,
  // again and again until the job ran out of attempts.
  std::optional<std::chrono::steady_clock::time_point> connected[2];

  const int kJobs = 99;
  const int coordinator_kill_at[3] = {20, 45, 70};  // done jobs
  int coordinator_kills = 0, worker_kills = 0;
  const auto deadline = std::chrono::steady_clock::now() + seconds(180);
  auto next_worker_kill = std::chrono::steady_clock::now() + milliseconds(700 + rng() % 600);
  int rc = -1;
  while (std::chrono::steady_clock::now() < deadline) {
    rc = coordinator->Wait(milliseconds(50));
    if (rc != -1) break;
    const int done = CountState(ReadJobs(db), "done");
    if (coordinator_kills < 3 && done >= coordinator_kill_at[coordinator_kills]) {
      coordinator->Signal(SIGKILL);
      ASSERT_EQ(coordinator->Wait(), 128 + SIGKILL);
      ++coordinator_kills;
      std::this_thread::sleep_for(milliseconds(200 + rng() % 400));
      coordinator = start_coordinator(ep);
    }
    // Once every job is done the coordinator only lingers: a worker started now could miss it.
    const auto now = std::chrono::steady_clock::now();
    for (int w = 0; w < 2; ++w) {
      if (!connected[w] && workers[w]->err().find("connected to") != std::string::npos)
        connected[w] = now;
    }
    const int slot = static_cast<int>(rng() % 2);
    if (done < kJobs && now >= next_worker_kill && connected[slot] &&
        now - *connected[slot] >= milliseconds(1500)) {
      workers[slot]->Signal(SIGKILL);
      workers[slot]->Wait(seconds(5));
      ++worker_kills;
      workers[slot] = start_worker(slot);
      connected[slot].reset();
      next_worker_kill = std::chrono::steady_clock::now() + milliseconds(700 + rng() % 600);
    }
  }
  ASSERT_EQ(rc, 0) << "coordinator " << coordinator_runs << ": " << coordinator->err();
  const double study_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - (deadline - seconds(180)))
          .count();
  std::printf("kill schedule: %d jobs, %d worker kills, %d coordinator kills, %.1f s\n", kJobs,
              worker_kills, coordinator_kills, study_s);
  EXPECT_EQ(coordinator_kills, 3);
  EXPECT_GE(worker_kills, 3);

  const auto jobs = ReadJobs(db);
  ASSERT_EQ(static_cast<int>(jobs.size()), kJobs);
  EXPECT_EQ(CountState(jobs, "done"), kJobs);
  EXPECT_EQ(CountState(jobs, "failed"), 0);
  // Exactly one accepted result per job.
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_results"), kJobs);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome = 'done'"), kJobs);
  EXPECT_EQ(QueryInt(db, "SELECT count(DISTINCT job_id) FROM job_attempts WHERE outcome = 'done'"),
            kJobs);
  // Only a killed worker's running job counts as a failure; a coordinator restart costs none.
  EXPECT_LE(QueryInt(db, "SELECT sum(failures) FROM jobs"), worker_kills);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome = 'failed'"), 0);
  for (auto& w : workers) EXPECT_EQ(w->Wait(seconds(15)), 0) << w->err();
}

}  // namespace
}  // namespace vabs::testing
