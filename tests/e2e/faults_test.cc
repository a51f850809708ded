// End-to-end fault tests of the worker side: workers that differ in --threads give one answer,
// and a full artifact store fails the job once, naming the file, with nothing left behind.
#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "tests/e2e/process.h"
#include "tests/e2e/study_db.h"

namespace vabs::testing {
namespace {

using std::chrono::seconds;

// Real collect and training jobs at 64x32, fixed at two compute threads; the evaluation after
// them takes minutes, so the runs below stop once training is done.
constexpr char kThreadsStudy[] = R"(name: "threads"
seed: 11
collect { town: "Town01" weathers: [1] control_frames: 40 image_width: 64 image_height: 32 }
evaluate { town: "Town02" weathers: [10] routes: 1 repetitions: 1 }
densities: [EMPTY]
training_seeds: [1, 2]
policy { backbone: "resnet_small" iterations: 2 batch: 4 learning_rate: 2e-4 }
variant { name: "priv6" privileged { classes: SIX } }
compute_threads: 2
)";

// What a job's result says about its output, by key: "digest" and "sha256 path" of each
// artifact, of the done jobs.
std::map<std::string, std::set<std::string>> ResultHashes(const std::string& db_path) {
  std::map<std::string, std::set<std::string>> out;
  results::OpenOptions ro;
  ro.read_only = true;
  auto db = results::Db::Open(db_path, ro);
  if (!db.ok()) return out;
  auto q = (*db)->Prepare(
      "SELECT j.key, 'digest ' || r.digest FROM jobs j JOIN job_results r ON r.job_id = j.id"
      " WHERE j.state = 'done' UNION ALL SELECT a.job_key, a.sha256 || ' ' || a.path"
      " FROM artifacts a JOIN jobs j ON j.key = a.job_key WHERE j.state = 'done'");
  if (!q.ok()) return out;
  while (true) {
    auto row = q->Step();
    if (!row.ok() || !*row) break;
    out[q->ColumnText(0)].insert(q->ColumnText(1));
  }
  return out;
}

// Runs kThreadsStudy on a coordinator with one worker per --threads value until the collect,
// the abstraction and both trainings are done, then stops it; returns their result hashes.
std::map<std::string, std::set<std::string>> RunUntilTrained(const TempDir& dir,
                                                             const std::string& name,
                                                             const std::vector<int>& threads) {
  const std::string spec = dir / "threads.textproto";
  WriteText(spec, kThreadsStudy);
  const std::string db = dir / (name + ".db");
  Process coordinator(Concat({"coordinator", spec, "--db", db, "--store", dir / (name + ".store"),
                              "--bind", "tcp://127.0.0.1:*", "--endpoint-file",
                              dir / (name + ".ep")},
                             kFastCoordinator),
                      dir / (name + ".out"));
  const std::string ep = WaitForEndpoint(dir / (name + ".ep"));
  EXPECT_FALSE(ep.empty()) << coordinator.err();
  std::vector<std::unique_ptr<Process>> workers;
  for (size_t i = 0; i < threads.size(); ++i) {
    const std::string id = name + "-w" + std::to_string(i);
    workers.push_back(std::make_unique<Process>(
        Concat({"worker", "--connect", ep, "--id", id, "--threads", std::to_string(threads[i])},
               kFast),
        dir / (id + ".out")));
  }
  const auto trained = [&] {
    int done = 0;
    for (const auto& [key, j] : ReadJobs(db)) {
      done += j.state == "done" && j.stage != "evaluate";
    }
    return done == 4;
  };
  EXPECT_TRUE(WaitFor(trained, seconds(240))) << coordinator.err();
  coordinator.Signal(SIGTERM);
  EXPECT_EQ(coordinator.Wait(seconds(30)), 3) << "stopped, resumable: " << coordinator.err();
  for (auto& w : workers) w->Wait(seconds(10));
  return ResultHashes(db);
}

// Workers offering 1 and 2 threads on one study give the results (digests and artifact hashes)
// of a single worker: a job runs with the threads its study fixes.
TEST(Faults, WorkersWithDifferentThreadsGiveTheAnswerOfOneWorker) {
  TempDir dir;
  const auto one = RunUntilTrained(dir, "one", {1});
  const auto two = RunUntilTrained(dir, "two", {1, 2});
  ASSERT_EQ(one.size(), 4u) << "collect, the privileged abstraction and two trainings";
  EXPECT_EQ(one, two);
  for (const auto& [key, hashes] : one) EXPECT_GE(hashes.size(), 2u) << key << ": no artifacts";
  // Both trainings of the two-worker run ran at once, one on each worker.
  EXPECT_EQ(QueryInt(dir / "two.db",
                     "SELECT count(DISTINCT worker) FROM jobs WHERE stage = 'train_policy'"),
            2);
}

// Every file under `root` (the store's .staging included), relative to it.
std::vector<std::string> FilesUnder(const std::string& root) {
  std::vector<std::string> out;
  std::error_code ec;
  for (auto it = std::filesystem::recursive_directory_iterator(root, ec);
       !ec && it != std::filesystem::recursive_directory_iterator(); it.increment(ec)) {
    out.push_back(std::filesystem::relative(it->path(), root).string());
  }
  return out;
}

// A worker whose writes fail past 100 bytes (RLIMIT_FSIZE: as a full disk, without root) cannot
// store its first result: the job fails once (max_attempts 1), the error names the file and
// says the disk is full, and the store holds no partial file or staging folder. Once there is
// room, `vabs retry` and a healthy worker finish the study.
TEST(Faults, FullStoreFailsTheJobOnceNamingTheFileAndLeavesNothingBehind) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SmallStudy("fullstore", "synthetic { kind: HASH_CHAIN iterations: 1000 }", 1,
                             "[EMPTY]") +
                      "retry { max_attempts: 1 }\n");
  const std::string db = dir / "study.db", store = dir / "store";
  {
    Process coordinator(Concat({"coordinator", spec, "--db", db, "--store", store, "--bind",
                                "tcp://127.0.0.1:*", "--endpoint-file", dir / "ep"},
                               kFastCoordinator),
                        dir / "coordinator.out");
    const std::string ep = WaitForEndpoint(dir / "ep");
    ASSERT_FALSE(ep.empty()) << coordinator.err();
    SpawnOptions full;
    full.file_size_limit = 100;
    Process worker(Concat({"worker", "--connect", ep, "--id", "full"}, kFast), dir / "full.out",
                   full);
    EXPECT_EQ(coordinator.Wait(seconds(30)), 1) << "a study with a failed job exits 1";
    EXPECT_EQ(worker.Wait(seconds(10)), 0);
  }
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts"), 1);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM job_attempts WHERE outcome = 'failed' AND error"
                         " LIKE 'storing the result: %" + store + "/%result.pb: write failed"
                         " (File too large); the disk is full%'"),
            1);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM jobs WHERE state = 'failed'"), 3)
      << "the job and the two blocked behind it";
  EXPECT_EQ(FilesUnder(store), std::vector<std::string>{".staging"})
      << "a partial file or the job's staging folder was left in the store";

  Process retry({"retry", db}, dir / "retry.out");
  ASSERT_EQ(retry.Wait(), 0) << retry.err();
  Process local({"local", spec, "--db", db, "--store", store, "--no-progress"},
                dir / "local.out");
  EXPECT_EQ(local.Wait(), 0) << local.err();
  EXPECT_EQ(CountState(ReadJobs(db), "done"), 3);
}

}  // namespace
}  // namespace vabs::testing
