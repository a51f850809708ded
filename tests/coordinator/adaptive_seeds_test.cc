// Adaptive seeds: the decision rule on hand-computed cells, and a real coordinator that adds
// seeds to the variant whose interval is wide (and not to the one whose interval is narrow),
// records why, shows it in the report, and serves the same DAG after a restart.
#include "coordinator/adaptive_seeds.h"

#include <gtest/gtest.h>

#include <filesystem>

#include <map>
#include <thread>

#include "coordinator/coordinator.h"
#include "coordinator/study_plan.h"
#include "results/db.h"
#include "results/report.h"
#include "tests/coordinator/test_worker.h"

namespace vabs::coordinator {
namespace {

proto::StudySpec Spec(int min, int max, double target) {
  auto spec = ParseStudySpec(std::string(R"pb(
    name: "adaptive"
    seed: 7
    collect { town: "Town01" weathers: [1] control_frames: 100 }
    evaluate { town: "Town02" weathers: [10] routes: 20 repetitions: 1 }
    densities: [EMPTY]
    policy { iterations: 10 batch: 4 }
    variant { name: "noisy" rgb {} }
    variant { name: "steady" privileged { classes: SIX } }
    synthetic { kind: NOOP }
  )pb") + "seeds { min: " + std::to_string(min) + " max: " + std::to_string(max) +
                                 " ci95_below: " + std::to_string(target) + " }",
                             "adaptive.textproto");
  if (!spec.ok()) ADD_FAILURE() << spec.status().ToString();
  VABS_CHECK(spec.ok());
  return *spec;
}

SeedCell Cell(std::vector<double> success) {
  return {"Town02", "test", "dense", std::move(success)};
}

TEST(DecideSeeds, AddsWhatTheWidestCellNeeds) {
  const proto::StudySpec spec = Spec(3, 10, 5.0);
  // 50, 60, 70: std 10, CI 4.3027 * 10 / sqrt(3) = 24.84 > 5. Seeds needed:
  // n = 17: t(16) = 2.1199, 2.1199 * 10 / sqrt(17) = 5.14; n = 18: 2.1098 * 10 / sqrt(18) = 4.97.
  // So 18 are needed; 7 can be added before seeds.max 10: seeds 4..10.
  const SeedDecision d = DecideSeeds(spec, "hybrid", {Cell({60, 61, 60}), Cell({50, 60, 70})}, 3, 0);
  ASSERT_TRUE(d.ci95.has_value());
  EXPECT_NEAR(*d.ci95, 24.8417, 1e-3);
  EXPECT_EQ(d.seeds, (std::vector<uint64_t>{4, 5, 6, 7, 8, 9, 10}));
  EXPECT_EQ(d.seeds_finished, 3);
  ASSERT_EQ(d.messages.size(), 7u);
  EXPECT_EQ(d.messages[0],
            "added seed 4 to hybrid: CI 24.8 > 5.0 (Town02 test dense, 3 seeds, std 10.0); "
            "about 18 seeds needed, seeds.max 10");
}

TEST(DecideSeeds, StopsAtTheTargetAtMaxAndWithoutResults) {
  const proto::StudySpec spec = Spec(3, 10, 5.0);
  // 60, 61, 60: CI 4.3027 * 0.577 / sqrt(3) = 1.43 <= 5: done.
  EXPECT_TRUE(DecideSeeds(spec, "v", {Cell({60, 61, 60})}, 3, 0).seeds.empty());
  // Wide, but seeds.max is planned already: nothing added, and the log says why.
  const SeedDecision at_max = DecideSeeds(spec, "v", {Cell({0, 100, 50})}, 10, 7);
  EXPECT_TRUE(at_max.seeds.empty());
  ASSERT_EQ(at_max.messages.size(), 1u);
  EXPECT_NE(at_max.messages[0].find("seeds.max 10 is reached"), std::string::npos);
  // Every evaluation failed: more seeds would not help.
  EXPECT_TRUE(DecideSeeds(spec, "v", {}, 3, 0).seeds.empty());
  // One finished seed: no interval yet, one more seed; the sequence continues after the
  // seeds added so far.
  const SeedDecision one = DecideSeeds(spec, "v", {Cell({40})}, 5, 2);
  EXPECT_EQ(one.seeds, (std::vector<uint64_t>{6}));
  EXPECT_FALSE(one.ci95.has_value());
}

TEST(StudySpecSeeds, ValidationNamesTheField) {
  auto bad = ParseStudySpec(R"pb(
    name: "adaptive"
    collect { town: "Town01" weathers: [1] control_frames: 100 }
    evaluate { town: "Town02" weathers: [10] routes: 20 repetitions: 1 }
    densities: [EMPTY]
    training_seeds: [1, 2]
    policy { iterations: 10 batch: 4 }
    variant { name: "rgb" rgb {} }
    seeds { min: 1 max: 0 ci95_below: -1 }
  )pb", "bad.textproto");
  ASSERT_FALSE(bad.ok());
  const std::string m = bad.status().message();
  EXPECT_NE(m.find("bad.textproto:9:13: field seeds.min: must be >= 2"), std::string::npos) << m;
  EXPECT_NE(m.find("field seeds.max: must be in seeds.min..100"), std::string::npos) << m;
  EXPECT_NE(m.find("field seeds.ci95_below: must be in (0, 100]"), std::string::npos) << m;
  EXPECT_NE(m.find("field training_seeds: lists 2 seeds but seeds.min is 1"), std::string::npos)
      << m;
  // Without training_seeds, adaptive seeds start at 1..min.
  const proto::StudySpec spec = Spec(3, 6, 10.0);
  EXPECT_EQ(TrainingSeeds(spec), (std::vector<uint64_t>{1, 2, 3}));
  EXPECT_EQ(AddedTrainingSeed(spec, 1), 4u);
}

// Success of each model: "noisy" swings with its training seed, "steady" barely moves.
double SuccessPct(const std::string& variant, uint64_t seed) {
  static const std::map<uint64_t, double> kNoisy = {{1, 10}, {2, 90}, {3, 50},
                                                    {4, 20}, {5, 80}, {6, 40}};
  if (variant == "noisy") return kNoisy.at(seed);
  return seed == 3 ? 85 : 80;
}

// Evaluations come back with 20 episodes whose success share is SuccessPct.
void Answer(const proto::JobSpec& job, proto::JobResult* r) {
  if (job.labels().stage() != "evaluate") return;
  const int successes =
      static_cast<int>(SuccessPct(job.labels().variant(), job.labels().training_seed()) / 5);
  for (int route = 0; route < 20; ++route) {
    auto* e = r->add_episodes();
    e->set_route(route);
    e->set_weather(10);
    e->set_outcome(route < successes ? proto::SUCCESS : proto::TIMEOUT);
    e->set_steps(100);
    e->set_seed(job.seed());
  }
}

std::string TempDb() {
  const char* tmp = std::getenv("TMPDIR");
  std::string pattern = std::string(tmp && *tmp ? tmp : "/tmp") + "/vabs_adaptive_XXXXXX";
  VABS_CHECK(mkdtemp(pattern.data()) != nullptr);
  return pattern + "/adaptive.db";
}

// Runs the study to the end with one TestWorker; returns the jobs it was handed.
std::vector<proto::JobSpec> RunStudy(const proto::StudySpec& spec, const std::string& db) {
  StudyInput study;
  study.name = spec.name();
  study.seed = spec.seed();
  study.spec_text = spec.ShortDebugString();
  study.jobs = PlanStudy(spec);
  study.spec = spec;
  CoordinatorOptions options;
  options.db_path = db;
  auto coordinator = Coordinator::Create(options, std::move(study));
  VABS_CHECK(coordinator.ok());
  Status run;
  std::thread serve([&] { run = (*coordinator)->Run(); });
  testing::TestWorker worker((*coordinator)->endpoint(), 1, Answer);
  const bool served = worker.Serve();
  serve.join();
  EXPECT_TRUE(served);
  EXPECT_TRUE(run.ok()) << run.ToString();
  return worker.assigned();
}

TEST(AdaptiveSeeds, AddsSeedsOnlyWhereTheIntervalIsWide) {
  const proto::StudySpec spec = Spec(3, 6, 10.0);
  const std::string db_path = TempDb();
  const auto assigned = RunStudy(spec, db_path);
  // Planned: collect, abstract (steady), 2 x 3 x (train + evaluate) = 14; added: noisy seeds
  // 4, 5, 6 (its first three give 10, 90, 50: CI 99.4 > 10), 2 jobs each.
  EXPECT_EQ(assigned.size(), 14u + 6u);

  results::OpenOptions ro;
  ro.read_only = true;
  auto db = results::Db::Open(db_path, ro);
  ASSERT_TRUE(db.ok());
  auto decisions = (*db)->Prepare(
      "SELECT variant, training_seed, seeds_finished, round(ci95, 2), message FROM "
      "seed_decisions ORDER BY rowid");
  ASSERT_TRUE(decisions.ok());
  std::vector<uint64_t> seeds;
  while (*decisions->Step()) {
    EXPECT_EQ(decisions->ColumnText(0), "noisy");
    EXPECT_EQ(decisions->ColumnInt(2), 3);
    EXPECT_NEAR(decisions->ColumnDouble(3), 99.37, 0.01);  // 4.3027 * 40 / sqrt(3)
    seeds.push_back(static_cast<uint64_t>(decisions->ColumnInt(1)));
  }
  EXPECT_EQ(seeds, (std::vector<uint64_t>{4, 5, 6}));
  // planned_cells now has six seeds of noisy and three of steady, all done.
  EXPECT_EQ(*(*db)->QueryInt("SELECT count(DISTINCT training_seed) FROM planned_cells WHERE "
                             "variant = 'noisy' AND state = 'done'"),
            6);
  EXPECT_EQ(*(*db)->QueryInt("SELECT count(DISTINCT training_seed) FROM planned_cells WHERE "
                             "variant = 'steady'"),
            3);
  // The report shows the decisions.
  auto report = results::BuildReport(**db);
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  const std::string md = results::RenderMarkdown(*report);
  EXPECT_NE(md.find("added seed 4 to noisy: CI 99.4 > 10.0 (Town02 test empty, 3 seeds, std "
                    "40.0)"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("6/6 seeds"), std::string::npos);
  db->reset();

  // A restart on the same file serves the same DAG: the added seeds are back, all done, so
  // nothing runs again and nothing is added.
  StudyInput study;
  study.name = spec.name();
  study.seed = spec.seed();
  study.spec_text = spec.ShortDebugString();
  study.jobs = PlanStudy(spec);
  study.spec = spec;
  CoordinatorOptions options;
  options.db_path = db_path;
  auto restarted = Coordinator::Create(options, std::move(study));
  ASSERT_TRUE(restarted.ok()) << restarted.status().ToString();
  EXPECT_EQ((*restarted)->snapshot().jobs.total(), 20);
  EXPECT_EQ((*restarted)->snapshot().jobs.done, 20);
  EXPECT_TRUE((*restarted)->Run().ok());
  restarted->reset();
  auto db2 = results::Db::Open(db_path, ro);
  ASSERT_TRUE(db2.ok());
  EXPECT_EQ(*(*db2)->QueryInt("SELECT count(*) FROM seed_decisions"), 3);
  EXPECT_EQ(*(*db2)->QueryInt("SELECT count(*) FROM study_jobs"), 20);
  db2->reset();
  std::filesystem::remove_all(std::filesystem::path(db_path).parent_path());
}

}  // namespace
}  // namespace vabs::coordinator
