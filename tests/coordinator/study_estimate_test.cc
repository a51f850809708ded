// `vabs plan`: jobs per kind and CPU hours from static, measured and adaptive-seed plans.
#include "coordinator/study_estimate.h"

#include <gtest/gtest.h>

#include "coordinator/cost_model.h"
#include "coordinator/study_plan.h"
#include "results/db.h"
#include "shared/job_key.h"

namespace vabs::coordinator {
namespace {

proto::StudySpec Spec(const std::string& extra = "") {
  auto spec = ParseStudySpec(R"pb(
    name: "sizing"
    collect { town: "Town01" weathers: [1, 3] control_frames: 2000 perception_images: 400 }
    evaluate { town: "Town02" weathers: [10, 14] routes: 25 repetitions: 1 }
    densities: [EMPTY, DENSE]
    policy { iterations: 1000 batch: 100 }
    perception { iterations: 100 batch: 10 }
    variant { name: "rgb" rgb {} }
    variant { name: "std6" standard { classes: SIX labelled_images: 400 } }
    synthetic { kind: NOOP }
  )pb" + extra, "sizing.textproto");
  if (!spec.ok()) ADD_FAILURE() << spec.status().ToString();
  return *spec;
}

const KindEstimate& Kind(const PlanEstimate& plan, const std::string& kind) {
  for (const auto& k : plan.kinds) {
    if (k.kind == kind) return k;
  }
  ADD_FAILURE() << "no kind " << kind;
  return plan.kinds.front();
}

TEST(PlanEstimate, JobsAndHoursPerKind) {
  const PlanEstimate plan = EstimatePlan(Spec("training_seeds: [1, 2, 3]"));
  EXPECT_TRUE(plan.synthetic);  // estimated as the real kinds all the same
  std::vector<std::string> kinds;
  for (const auto& k : plan.kinds) kinds.push_back(k.kind);
  EXPECT_EQ(kinds, (std::vector<std::string>{"collect", "train_perception", "abstract",
                                             "train_policy", "evaluate"}));
  EXPECT_EQ(Kind(plan, "collect").jobs, 2);
  // Work in units of resnet_small at 100x44: the spec's 200x88 counts 4 a frame or sample.
  EXPECT_DOUBLE_EQ(Kind(plan, "collect").units, 2400 * 4);
  EXPECT_EQ(Kind(plan, "abstract").jobs, 1);
  EXPECT_DOUBLE_EQ(Kind(plan, "abstract").units, 2000 * 4);  // the control set's frames
  const KindEstimate& train = Kind(plan, "train_policy");
  EXPECT_EQ(train.jobs, 6);
  EXPECT_DOUBLE_EQ(train.units, 6 * 1000 * 100.0 * 4);
  EXPECT_NEAR(train.cpu_hours, 2.4e6 * 1.8e-3 / 3600, 1e-12);
  EXPECT_FALSE(train.rate.measured);
  // 2 variants x 3 seeds x 2 densities; 25 routes x 2 weathers x (865 + 1922) / 2 steps.
  const KindEstimate& eval = Kind(plan, "evaluate");
  EXPECT_EQ(eval.jobs, 12);
  EXPECT_DOUBLE_EQ(eval.units, 6 * 50 * (865.0 + 1922.0) * 4);
  EXPECT_EQ(plan.jobs, 2 + 1 + 1 + 6 + 12);
  double hours = 0;
  for (const auto& k : plan.kinds) hours += k.cpu_hours;
  EXPECT_DOUBLE_EQ(plan.cpu_hours, hours);
  EXPECT_EQ(plan.jobs_at_max_seeds, plan.jobs);
  const std::string text = FormatPlanEstimate(plan);
  EXPECT_NE(text.find("estimate: small CILRS ResNet"), std::string::npos) << text;
  EXPECT_EQ(PlanEstimateJson(plan)["kinds"][3]["kind"], "train_policy");
}

TEST(PlanEstimate, MeasuredRatesAndAdaptiveSeeds) {
  std::map<std::string, Rate> measured = {{"train_policy", {1e-3, "measured: 6 jobs", true}}};
  const PlanEstimate plan =
      EstimatePlan(Spec("seeds { min: 3 max: 5 ci95_below: 5 }"), measured);
  const KindEstimate& train = Kind(plan, "train_policy");
  EXPECT_TRUE(train.rate.measured);
  EXPECT_NEAR(train.cpu_hours, 2.4e6 * 1e-3 / 3600, 1e-12);
  EXPECT_TRUE(plan.adaptive_seeds);
  EXPECT_EQ(train.jobs, 6);               // 1..3 at first
  EXPECT_EQ(train.jobs_at_max_seeds, 10);  // 5 seeds in both variants
  EXPECT_EQ(Kind(plan, "evaluate").jobs_at_max_seeds, 20);
  EXPECT_EQ(Kind(plan, "collect").jobs_at_max_seeds, 2);
  EXPECT_NE(FormatPlanEstimate(plan).find("with adaptive seeds grown to seeds.max"),
            std::string::npos);
}

// A chain 0 -> 1 -> 2 of 10 s each and three independent 10 s jobs planned before it, on two
// workers. Plan order: two short ones, then the third beside the chain's head, then the rest
// of the chain alone: 40 s. Critical path: the chain on one worker, the short ones on the
// other: 30 s, the bound (chain 30 s = 60 s / 2 workers).
TEST(SimulateMakespan, CriticalPathBeatsPlanOrder) {
  std::vector<proto::JobSpec> jobs;
  for (int i = 0; i < 3; ++i) {
    proto::JobSpec j;
    j.set_kind(proto::NOOP);
    j.set_seed(100 + i);
    FinalizeJobSpec(&j);
    jobs.push_back(j);
  }
  for (int i = 0; i < 3; ++i) {
    proto::JobSpec j;
    j.set_kind(proto::NOOP);
    j.set_seed(i);
    if (i > 0) j.add_input_keys(jobs.back().key());
    FinalizeJobSpec(&j);
    jobs.push_back(j);
  }
  const std::vector<double> seconds(6, 10.0);
  EXPECT_DOUBLE_EQ(SimulateMakespan(jobs, seconds, 2, false), 40.0);
  EXPECT_DOUBLE_EQ(SimulateMakespan(jobs, seconds, 2, true), 30.0);
  EXPECT_DOUBLE_EQ(SimulateMakespan(jobs, seconds, 1, true), 60.0);

  const PlanEstimate plan = EstimatePlan(Spec("training_seeds: [1, 2, 3]"), {}, 2);
  ASSERT_TRUE(plan.schedule.has_value());
  EXPECT_EQ(plan.schedule->workers, 2);
  EXPECT_NEAR(plan.schedule->lower_bound_h, std::max(plan.cpu_hours / 2, plan.schedule->critical_path_h), 1e-12);
  EXPECT_GE(plan.schedule->makespan_h, plan.schedule->lower_bound_h - 1e-9);
  EXPECT_LE(plan.schedule->makespan_h, plan.schedule->fifo_makespan_h + 1e-9);
}

TEST(MeasuredRates, SecondsPerUnitOfJobsThatRan) {
  auto db = results::Db::Open(":memory:");
  ASSERT_TRUE(db.ok());
  proto::JobSpec collect;
  collect.set_kind(proto::COLLECT);
  collect.mutable_collect()->set_frames(1000);
  FinalizeJobSpec(&collect);
  proto::JobSpec abstract;
  abstract.set_kind(proto::ABSTRACT);
  abstract.add_input_keys(collect.key());
  FinalizeJobSpec(&abstract);
  proto::JobSpec imported = collect;
  imported.mutable_collect()->set_frames(5);
  FinalizeJobSpec(&imported);
  const struct {
    const proto::JobSpec* spec;
    const char* worker;
    double wall_s;
  } kRows[] = {{&collect, "w1", 2.0}, {&abstract, "w1", 3.0}, {&imported, "artifact-store", 99}};
  for (const auto& r : kRows) {
    auto st = (*db)->Prepare(
        "INSERT INTO jobs(key, kind, kind_version, seed, spec, state, created_at, worker, wall_s)"
        " VALUES (?1, 'x', 1, 0, ?2, 'done', '', ?3, ?4)");
    ASSERT_TRUE(st.ok());
    st->Bind(1, r.spec->key()).BindBlob(2, r.spec->SerializeAsString()).Bind(3, r.worker);
    st->Bind(4, r.wall_s);
    ASSERT_TRUE(st->Run().ok());
  }
  auto rates = MeasuredRates(**db);
  ASSERT_TRUE(rates.ok()) << rates.status().ToString();
  // Per unit of 100x44 (the specs' 0 x 0 is the 200x88 crop: 4 units a frame).
  EXPECT_DOUBLE_EQ(rates->at("collect").seconds_per_unit, 2.0 / 4000);  // imported one left out
  EXPECT_DOUBLE_EQ(rates->at("abstract").seconds_per_unit, 3.0 / 4000);
  EXPECT_TRUE(rates->at("collect").measured);
  EXPECT_NE(rates->at("collect").source.find("measured: 1 jobs"), std::string::npos);
  EXPECT_EQ(rates->count("evaluate"), 0u);
}

// The estimate follows the backbone, the resolution and the threads, and says when --from's
// rates were measured on another policy configuration.
TEST(PlanEstimate, ScalesWithBackboneResolutionAndThreads) {
  proto::StudySpec small = Spec("training_seeds: [1, 2, 3]");
  small.mutable_collect()->set_image_width(100);
  small.mutable_collect()->set_image_height(44);
  proto::StudySpec big = Spec("training_seeds: [1, 2, 3]");
  big.mutable_policy()->set_backbone("resnet18");  // at the spec's 200x88
  const PlanEstimate a = EstimatePlan(small), b = EstimatePlan(big);
  EXPECT_EQ(a.configurations, std::vector<std::string>{"resnet_small 100x44"});
  EXPECT_EQ(b.configurations, std::vector<std::string>{"resnet18 200x88"});
  EXPECT_NEAR(Kind(b, "train_policy").cpu_hours / Kind(a, "train_policy").cpu_hours, 92.0, 1e-9);
  EXPECT_GT(b.gpu_days_policy_training, a.gpu_days_policy_training);
  const std::string text = FormatPlanEstimate(b);
  EXPECT_NE(text.find("GPU, not measured (no GPU here)"), std::string::npos) << text;
  EXPECT_NE(text.find("policies: resnet18 200x88"), std::string::npos) << text;
  // Rates measured on the small net: the ResNet-18 plan is warned, the small one is not.
  const std::map<std::string, Rate> measured = {{"train_policy", {2e-3, "measured: 3 jobs", true}}};
  const PlanEstimate warned = EstimatePlan(big, measured, 0, 1, {"resnet_small 100x44"});
  ASSERT_EQ(warned.warnings.size(), 1u);
  EXPECT_NE(warned.warnings[0].find("this study trains resnet18 200x88"), std::string::npos)
      << warned.warnings[0];
  EXPECT_TRUE(EstimatePlan(small, measured, 0, 1, {"resnet_small 100x44"}).warnings.empty());
  // Two threads per worker: each job 1.43x faster, on twice the cores.
  const PlanEstimate one = EstimatePlan(small, {}, 2, 1), two = EstimatePlan(small, {}, 2, 2);
  EXPECT_NEAR(two.schedule->makespan_h, one.schedule->makespan_h / 1.43, 1e-9);
  EXPECT_NEAR(two.cpu_hours, one.cpu_hours * 2 / 1.43, 1e-9);
}

}  // namespace
}  // namespace vabs::coordinator
