// The study planner: the DAG shape (docs/design.md), distinct keys, seeds, and spec validation.
#include "coordinator/study_plan.h"

#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <set>

#include "shared/version.h"

namespace vabs::coordinator {
namespace {

proto::StudySpec Quick() {
  auto spec = LoadStudySpec(std::string(SourceDir()) + "/studies/quick_synthetic.textproto");
  EXPECT_TRUE(spec.ok()) << spec.status().ToString();
  return spec.ok() ? *spec : proto::StudySpec();
}

TEST(StudyPlan, QuickStudyHasThePapersDagShape) {
  const auto jobs = PlanStudy(Quick());
  std::map<std::string, int> stages;
  std::set<std::string> keys;
  std::map<std::string, const proto::JobSpec*> by_key;
  for (const auto& j : jobs) {
    ++stages[j.labels().stage()];
    EXPECT_TRUE(keys.insert(j.key()).second) << "duplicate key";
    EXPECT_EQ(j.kind(), proto::HASH_CHAIN);
    for (const auto& in : j.input_keys()) EXPECT_TRUE(by_key.count(in)) << "input after its user";
    by_key[j.key()] = &j;
  }
  EXPECT_EQ(stages["collect_control"], 1);
  EXPECT_EQ(stages["collect_perception"], 1);
  EXPECT_EQ(stages["train_perception"], 2);  // std6, hybrid: once per variant
  EXPECT_EQ(stages["abstract"], 3);          // every variant but rgb
  EXPECT_EQ(stages["train_policy"], 12);     // 4 variants x 3 seeds
  EXPECT_EQ(stages["evaluate"], 36);         // x 3 densities
  EXPECT_EQ(jobs.size(), 55u);
  EXPECT_TRUE(CheckRunnable(jobs, "quick").ok());
}

TEST(StudyPlan, ShippedStudiesValidateAndPlan) {
  for (const char* name : {"quick", "smoke", "paper", "slurm_test", "table2", "quick_all_routes"}) {
    auto spec = LoadStudySpec(std::string(SourceDir()) + "/studies/" + name + ".textproto");
    ASSERT_TRUE(spec.ok()) << name << ": " << spec.status().ToString();
    const auto jobs = PlanStudy(*spec);
    EXPECT_GT(jobs.size(), 0u) << name;
    EXPECT_TRUE(CheckRunnable(jobs, name).ok()) << name;
  }
  auto quick = LoadStudySpec(std::string(SourceDir()) + "/studies/quick.textproto");
  ASSERT_TRUE(quick.ok());
  EXPECT_FALSE(quick->has_synthetic()) << "the quick study runs the real job kinds";
  EXPECT_EQ(PlanStudy(*quick).size(), 61u);  // 55 + 6 cross-perception cells (3 seeds x 2)
}

// The presets that build on the quick study's store import its jobs: every job but their own
// evaluations has a key the quick study has.
TEST(StudyPlan, PresetsAfterTheQuickStudyReuseItsJobs) {
  auto quick = LoadStudySpec(std::string(SourceDir()) + "/studies/quick.textproto");
  ASSERT_TRUE(quick.ok());
  std::set<std::string> keys;
  for (const auto& job : PlanStudy(*quick)) keys.insert(job.key());
  auto all_routes = LoadStudySpec(std::string(SourceDir()) + "/studies/quick_all_routes.textproto");
  ASSERT_TRUE(all_routes.ok());
  int evaluations = 0;
  for (const auto& job : PlanStudy(*all_routes)) {
    if (job.kind() == proto::EVALUATE) {
      ++evaluations;
      EXPECT_FALSE(keys.count(job.key())) << "an evaluation of 25 routes has a key of 8";
    } else {
      EXPECT_TRUE(keys.count(job.key())) << job.labels().stage() << " " << job.labels().variant();
    }
  }
  EXPECT_EQ(evaluations, 18);  // 4 variants + 2 cross perceptions, 3 seeds, Empty
}

TEST(StudyPlan, PlanIsDeterministicAndSeedChangesKeys) {
  auto spec = Quick();
  const auto a = PlanStudy(spec), b = PlanStudy(spec);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i].key(), b[i].key());
  spec.set_seed(spec.seed() + 1);
  const auto c = PlanStudy(spec);
  EXPECT_NE(a[0].key(), c[0].key());
  EXPECT_NE(a[0].seed(), c[0].seed());
}

// The study fixes every job's compute threads, and they are part of its key: a thread count
// changes a training job's weights, so two counts never share a key. One thread (0 or 1)
// keeps the keys one-thread studies always had.
TEST(StudyPlan, ComputeThreadsAreFixedByTheStudyAndInTheKeys) {
  auto spec = Quick();
  spec.clear_synthetic();
  const auto unset = PlanStudy(spec);
  spec.set_compute_threads(1);
  const auto one = PlanStudy(spec);
  spec.set_compute_threads(2);
  const auto two = PlanStudy(spec);
  ASSERT_EQ(unset.size(), two.size());
  for (size_t i = 0; i < unset.size(); ++i) {
    EXPECT_EQ(unset[i].key(), one[i].key());
    EXPECT_NE(unset[i].key(), two[i].key());
    EXPECT_EQ(unset[i].compute_threads(), 0);
    EXPECT_EQ(two[i].compute_threads(), 2);
  }
  std::ifstream in(std::string(SourceDir()) + "/studies/quick.textproto");
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto bad = ParseStudySpec(text + "\ncompute_threads: 300\n", "quick.textproto");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("compute_threads"), std::string::npos)
      << bad.status().message();
}

TEST(StudyPlan, RealKindsArePlannedAndRunnable) {
  auto spec = Quick();
  spec.clear_synthetic();
  const auto jobs = PlanStudy(spec);
  EXPECT_EQ(jobs[0].kind(), proto::COLLECT);
  EXPECT_EQ(jobs.back().kind(), proto::EVALUATE);
  EXPECT_EQ(jobs.back().evaluate().routes(), spec.evaluate().routes());
  EXPECT_TRUE(CheckRunnable(jobs, "quick.textproto").ok());
}

TEST(StudyPlan, FailStagesTurnIntoFailJobs) {
  auto spec = Quick();
  spec.mutable_synthetic()->add_fail_stages("evaluate");
  int fails = 0;
  for (const auto& j : PlanStudy(spec)) fails += j.kind() == proto::FAIL;
  EXPECT_EQ(fails, 36);
}

TEST(StudyPlan, ValidationNamesFileLineAndField) {
  const std::string base =
      "name: \"x\"\nseed: 1\n"
      "collect { town: \"Town01\" weathers: [1] control_frames: 10 }\n"
      "evaluate { town: \"Town02\" weathers: [10] routes: 2 repetitions: 1 }\n"
      "densities: [EMPTY]\ntraining_seeds: [1]\npolicy { iterations: 1 batch: 1 }\n"
      "variant { name: \"rgb\" rgb {} }\nsynthetic { kind: NOOP }\n";
  EXPECT_TRUE(ParseStudySpec(base, "s.textproto").ok());
  struct Case {
    std::string find, replace, expect;  // find empty: append `replace`
  };
  for (const Case& c : std::vector<Case>{
           {"", "variant { name: \"rgb\" rgb {} }", "s.textproto:10:11: field variant[1].name"},
           {"", "training_seeds: [1]", "training_seeds[1]"},
           {"weathers: [10]", "weathers: [10, 15]", "s.textproto:4:"},
           {"weathers: [10]", "weathers: [10, 15]", "evaluate.weathers[1]"},
           {"", "variant { name: \"s\" standard { classes: SIX } }",
            "variant[1].standard.labelled_images"},
           {"kind: NOOP", "kind: NOOP fail_stages: [\"nope\"]", "unknown stage \"nope\""},
           {"", "traning_seeds: [2]", "s.textproto:10:1: unknown field \"traning_seeds\""},
       }) {
    std::string text = base;
    if (c.find.empty())
      text += c.replace + "\n";
    else
      text.replace(text.find(c.find), c.find.size(), c.replace);
    auto r = ParseStudySpec(text, "s.textproto");
    ASSERT_FALSE(r.ok()) << c.replace;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find(c.expect), std::string::npos)
        << "got: " << r.status().message();
  }
}

// The messages a person meets for the usual mistakes, each with file:line:col.
std::string SpecWith(const std::string& seeds, const std::string& densities,
                     const std::string& weathers) {
  return "name: \"s\"\n"                                                       // line 1
         "collect { town: \"Town01\" weathers: [1, 3] control_frames: 10 }\n"  // line 2
         "evaluate { town: \"Town02\" weathers: " + weathers + " routes: 5 repetitions: 1 }\n"
         "densities: " + densities + "\n"                                        // line 4
         "training_seeds: " + seeds + "\n"                                       // line 5
         "policy { iterations: 10 batch: 4 }\n"
         "variant { name: \"rgb\" rgb {} }\n"
         "synthetic { kind: NOOP }\n";
}

std::string Error(const std::string& text) {
  auto r = ParseStudySpec(text, "s.textproto");
  EXPECT_FALSE(r.ok());
  return r.ok() ? "" : r.status().message();
}

TEST(StudyPlan, NegativeSeedNamesTheField) {
  const std::string e = Error(SpecWith("[-1, 2, 3]", "[EMPTY]", "[10]"));
  EXPECT_NE(e.find("s.textproto:5:18: field training_seeds: a negative number"), std::string::npos)
      << e;
  EXPECT_NE(e.find(">= 0"), std::string::npos) << e;
}

TEST(StudyPlan, UnknownDensityListsTheValidValues) {
  const std::string e = Error(SpecWith("[1]", "[empty]", "[10]"));
  EXPECT_NE(e.find("s.textproto:4:"), std::string::npos) << e;
  EXPECT_NE(e.find("field densities: \"empty\" is not a valid value; use one of EMPTY, REGULAR, "
                   "DENSE (upper case: EMPTY)"),
            std::string::npos)
      << e;
}

TEST(StudyPlan, DuplicatesAreReportedAtTheirLineAndColumn) {
  // "training_seeds: [1, 2, 1]": the second 1 is at column 24.
  std::string e = Error(SpecWith("[1, 2, 1]", "[EMPTY]", "[10]"));
  EXPECT_NE(e.find("s.textproto:5:24: field training_seeds[2]: seed 1 is listed twice"),
            std::string::npos)
      << e;
  // Also over two occurrences of the field: "training_seeds: 1 training_seeds: [2, 1]".
  e = Error(SpecWith("1 training_seeds: [2, 1]", "[EMPTY]", "[10]"));
  EXPECT_NE(e.find("s.textproto:5:39: field training_seeds[2]: seed 1 is listed twice"),
            std::string::npos)
      << e;
  e = Error(SpecWith("[1]", "[EMPTY, DENSE, EMPTY]", "[10]"));
  EXPECT_NE(e.find("s.textproto:4:27: field densities[2]: density EMPTY is listed twice"),
            std::string::npos)
      << e;
}

TEST(StudyPlan, DuplicateWeathersAreRefused) {
  const std::string e = Error(SpecWith("[1]", "[EMPTY]", "[10, 10]"));
  EXPECT_NE(e.find("field evaluate.weathers[1]: weather 10 is listed twice"), std::string::npos)
      << e;
  EXPECT_NE(e.find("s.textproto:3:42:"), std::string::npos) << e;
}

TEST(StudyPlan, UnknownFailStageShowsTheSyntax) {
  std::string text = SpecWith("[1]", "[EMPTY]", "[10]");
  text.replace(text.find("synthetic { kind: NOOP }"), 24,
               "synthetic { kind: NOOP fail_stages: [\"eval\"] }");
  const std::string e = Error(text);
  EXPECT_NE(e.find("fail_stages: [\"evaluate\"]"), std::string::npos) << e;
}

// evaluate { cross_perception }: every privileged policy on each perception variant of its class
// set, test weathers only, the cross densities, the perception model as a second input.
TEST(StudyPlan, CrossPerceptionDrivesPrivilegedPoliciesOnEachPerception) {
  const std::string text =
      "name: \"x\"\nseed: 1\n"
      "collect { town: \"Town01\" weathers: [1] control_frames: 10 perception_images: 8 }\n"
      "evaluate { town: \"Town02\" weathers: [10, 14] train_weathers: [1] routes: 2 "
      "repetitions: 1 cross_perception: true cross_perception_densities: [EMPTY, DENSE] }\n"
      "densities: [EMPTY, REGULAR, DENSE]\ntraining_seeds: [1, 2]\n"
      "policy { iterations: 1 batch: 1 }\nperception { iterations: 1 }\n"
      "variant { name: \"priv6\" privileged { classes: SIX } }\n"
      "variant { name: \"priv7\" privileged { classes: SEVEN } }\n"
      "variant { name: \"std6\" standard { classes: SIX labelled_images: 8 } }\n"
      "variant { name: \"hybrid\" hybrid { labelled_images: 8 } }\n";
  auto spec = ParseStudySpec(text, "s.textproto");
  ASSERT_TRUE(spec.ok()) << spec.status().ToString();
  const auto jobs = PlanStudy(*spec);
  std::map<std::string, std::string> perception_key;  // variant -> train_perception key
  std::map<std::string, std::string> policy_key;      // variant/seed -> train_policy key
  for (const auto& j : jobs) {
    if (j.labels().stage() == "train_perception") perception_key[j.labels().variant()] = j.key();
    if (j.labels().stage() == "train_policy") {
      policy_key[j.labels().variant() + "/" + std::to_string(j.labels().training_seed())] = j.key();
    }
  }
  std::map<std::string, int> cross;  // label -> jobs
  for (const auto& j : jobs) {
    if (j.labels().stage() != "evaluate" || j.evaluate().perception_variant().empty()) continue;
    const std::string& label = j.labels().variant();
    ++cross[label];
    EXPECT_EQ(j.labels().weather_split(), "test") << label;
    EXPECT_NE(j.labels().density(), proto::REGULAR) << label;
    ASSERT_EQ(j.input_keys_size(), 2) << label;
    EXPECT_EQ(j.input_keys(0),
              policy_key["priv6/" + std::to_string(j.labels().training_seed())]) << label;
    EXPECT_EQ(j.input_keys(1), perception_key[j.evaluate().perception_variant()]) << label;
  }
  // priv7 has no SEVEN-class perception variant: no rows of its own.
  EXPECT_EQ(cross, (std::map<std::string, int>{{"priv6 on std6", 4}, {"priv6 on hybrid", 4}}));

  // Without a privileged variant of a perception variant's class set, the spec is refused.
  std::string bad = text;
  bad.replace(bad.find("classes: SIX } }"), 16, "classes: FIVE } }");
  auto r = ParseStudySpec(bad, "s.textproto");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("field evaluate.cross_perception: needs a privileged"),
            std::string::npos)
      << r.status().message();
  bad = text;
  bad.replace(bad.find("cross_perception: true "), 23, "");
  r = ParseStudySpec(bad, "s.textproto");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("cross_perception_densities: is set without"),
            std::string::npos)
      << r.status().message();
}

}  // namespace
}  // namespace vabs::coordinator

namespace vabs::coordinator {
namespace {

// What would fail only once jobs run stops at the spec: an image too small for the policy
// network, an unknown backbone, a training weather among the test weathers. Each names the
// field at its line and column and the allowed values.
TEST(StudyPlan, SpecsThatWouldFailInAJobStopAtTheSpec) {
  const std::string base =
      "name: \"x\"\nseed: 1\n"
      "collect { town: \"Town01\" weathers: [1, 3] control_frames: 10 }\n"      // line 3
      "evaluate { town: \"Town02\" weathers: [10] routes: 2 repetitions: 1 }\n"  // line 4
      "densities: [EMPTY]\ntraining_seeds: [1]\n"
      "policy { iterations: 1 batch: 1 }\n"  // line 7
      "variant { name: \"rgb\" rgb {} }\n";
  ASSERT_TRUE(ParseStudySpec(base, "s.textproto").ok());
  struct Case {
    std::string find, replace;
    std::vector<std::string> expect;
  };
  for (const Case& c : std::vector<Case>{
           {"control_frames: 10", "control_frames: 10 image_width: 7 image_height: 3",
            {"s.textproto:3:", "field collect.image_width: 7 is too small",
             "field collect.image_height: 3 is too small", "at least 16×16",
             "use 0 (200) or 16..800", "use 0 (88) or 16..600"}},
           {"control_frames: 10", "control_frames: 10 image_width: 16 image_height: 8",
            {"s.textproto:3:78: field collect.image_height: 8 is too small"}},
           {"control_frames: 10", "control_frames: 10 image_width: 5000",
            {"field collect.image_width: 5000 is out of range; use 0 (200) or 16..800"}},
           {"iterations: 1", "backbone: \"resnet50\" iterations: 1",
            {"s.textproto:7:10: field policy.backbone: \"resnet50\" is not a backbone",
             "resnet_small (the default), resnet18 or resnet34"}},
           {"iterations: 1", "iterations: 1 target_speed_quantile: 0.3",
            {"field policy.target_speed_quantile", "set speed_control: true or remove it"}},
           {"iterations: 1", "iterations: 1 speed_control: true speed_control_stop_mps: 12",
            {"field policy.speed_control_stop_mps", "must be in [0, 10] m/s"}},
           {"iterations: 1", "iterations: 1 speed_control_stop_mps: 2",
            {"field policy.speed_control_stop_mps", "set speed_control: true or remove it"}},
           {"weathers: [10]", "weathers: [10, 3]",
            {"s.textproto:4:42: field evaluate.weathers[1]: weather 3 is a training weather",
             "outside collect.weathers", "evaluate.train_weathers"}},
       }) {
    std::string text = base;
    text.replace(text.find(c.find), c.find.size(), c.replace);
    auto r = ParseStudySpec(text, "s.textproto");
    ASSERT_FALSE(r.ok()) << c.replace;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    for (const auto& e : c.expect) {
      EXPECT_NE(r.status().message().find(e), std::string::npos)
          << "missing \"" << e << "\" in: " << r.status().message();
    }
  }
  // The smallest size the network takes, the backbones it has, and a train weather evaluated
  // as such are accepted.
  std::string ok = base;
  ok.replace(ok.find("control_frames: 10"), 18, "control_frames: 10 image_width: 16 image_height: 16");
  ok.replace(ok.find("iterations: 1"), 13,
             "backbone: \"resnet34\" iterations: 1 speed_control: true "
             "target_speed_quantile: 0.4 speed_control_stop_mps: 2");
  ok.replace(ok.find("repetitions: 1"), 14, "repetitions: 1 train_weathers: [1, 3]");
  EXPECT_TRUE(ParseStudySpec(ok, "s.textproto").ok()) << ParseStudySpec(ok, "s.textproto").status().message();
}

// perception { augment_control }: the Standard and Hybrid abstract jobs label augmented frames;
// the privileged one has nothing to augment. Off, the keys are those of a spec without it.
TEST(StudyPlan, AugmentControlReachesThePerceptionVariantsAbstractJobs) {
  std::string text =
      "name: \"x\"\nseed: 1\n"
      "collect { town: \"Town01\" weathers: [1] control_frames: 10 perception_images: 8 }\n"
      "evaluate { town: \"Town02\" weathers: [10] routes: 2 repetitions: 1 }\n"
      "densities: [EMPTY]\ntraining_seeds: [1]\npolicy { iterations: 1 batch: 1 }\n"
      "perception { iterations: 1 augment_control: true }\n"
      "variant { name: \"priv6\" privileged { classes: SIX } }\n"
      "variant { name: \"std6\" standard { classes: SIX labelled_images: 8 } }\n";
  auto on = ParseStudySpec(text, "s.textproto");
  ASSERT_TRUE(on.ok()) << on.status().ToString();
  std::map<std::string, bool> photometric;
  for (const auto& j : PlanStudy(*on)) {
    if (j.labels().stage() == "abstract") {
      photometric[j.labels().variant()] = j.abstract().photometric();
    }
  }
  EXPECT_EQ(photometric, (std::map<std::string, bool>{{"priv6", false}, {"std6", true}}));
  text.replace(text.find(" augment_control: true"), 22, "");
  auto off = ParseStudySpec(text, "s.textproto");
  ASSERT_TRUE(off.ok());
  for (const auto& j : PlanStudy(*off)) {
    if (j.labels().stage() == "abstract") EXPECT_FALSE(j.abstract().photometric());
  }
}

// variant { policy { } }: its fields replace the study's for that variant's policies only. The
// jobs name what they run: the option set per variant gives the keys of the same option set
// study-wide, and the variant's perception net and abstraction keep their keys.
TEST(StudyPlan, AVariantsPolicyOptionsTrainItsPoliciesAlone) {
  const std::string head =
      "name: \"x\"\nseed: 1\n"
      "collect { town: \"Town01\" weathers: [1] control_frames: 10 perception_images: 8 }\n"
      "evaluate { town: \"Town02\" weathers: [10] routes: 2 repetitions: 1 }\n"
      "densities: [EMPTY]\ntraining_seeds: [1, 2]\n";
  const std::string perception = "perception { iterations: 1 }\n";
  auto keys = [](const proto::StudySpec& spec) {
    std::map<std::pair<std::string, std::string>, std::set<std::string>> by;
    for (const auto& j : PlanStudy(spec)) by[{j.labels().stage(), j.labels().variant()}].insert(j.key());
    return by;
  };
  auto per_variant = ParseStudySpec(
      head + "policy { iterations: 1 batch: 1 }\n" + perception +
          "variant { name: \"rgb\" rgb {} }\n"
          "variant { name: \"hybrid\" hybrid { labelled_images: 8 } policy { speed_control: true "
          "speed_control_stop_mps: 1.5 iterations: 3 } }\n",
      "s.textproto");
  ASSERT_TRUE(per_variant.ok()) << per_variant.status().ToString();
  for (const auto& j : PlanStudy(*per_variant)) {
    if (j.labels().stage() != "train_policy") continue;
    const auto& p = j.train_policy().policy();
    const bool hybrid = j.labels().variant() == "hybrid";
    EXPECT_EQ(p.speed_control(), hybrid) << j.labels().variant();
    EXPECT_EQ(p.speed_control_stop_mps(), hybrid ? 1.5 : 0.0);
    EXPECT_EQ(p.iterations(), hybrid ? 3 : 1);
    EXPECT_EQ(p.batch(), 1);  // the study's
    EXPECT_FALSE(j.train_policy().variant().has_policy());
  }
  const std::string without =
      "variant { name: \"rgb\" rgb {} }\nvariant { name: \"hybrid\" hybrid { labelled_images: 8 } }\n";
  auto plain = ParseStudySpec(head + "policy { iterations: 1 batch: 1 }\n" + perception + without,
                              "s.textproto");
  auto study_wide = ParseStudySpec(head +
                                       "policy { iterations: 3 batch: 1 speed_control: true "
                                       "speed_control_stop_mps: 1.5 }\n" +
                                       perception + without,
                                   "s.textproto");
  ASSERT_TRUE(plain.ok() && study_wide.ok());
  const auto a = keys(*per_variant), b = keys(*plain), c = keys(*study_wide);
  EXPECT_EQ(a.at({"train_policy", "rgb"}), b.at({"train_policy", "rgb"}));
  EXPECT_EQ(a.at({"train_policy", "hybrid"}), c.at({"train_policy", "hybrid"}));
  EXPECT_NE(a.at({"train_policy", "hybrid"}), b.at({"train_policy", "hybrid"}));
  for (const char* stage : {"train_perception", "abstract"}) {
    EXPECT_EQ(a.at({stage, "hybrid"}), b.at({stage, "hybrid"})) << stage;
  }
  EXPECT_NE(a.at({"evaluate", "hybrid"}), b.at({"evaluate", "hybrid"}));  // another policy
  EXPECT_EQ(a.at({"evaluate", "rgb"}), b.at({"evaluate", "rgb"}));
}

// A variant's policy options are checked in the policy they make, and named where written.
TEST(StudyPlan, AVariantsPolicyOptionsAreCheckedWhereTheyAreWritten) {
  const std::string head =
      "name: \"x\"\nseed: 1\n"
      "collect { town: \"Town01\" weathers: [1] control_frames: 10 }\n"
      "evaluate { town: \"Town02\" weathers: [10] routes: 2 repetitions: 1 }\n"
      "densities: [EMPTY]\ntraining_seeds: [1]\n";
  for (const auto& [policies, expect] : std::vector<std::pair<std::string, std::string>>{
           {"policy { iterations: 1 batch: 1 }\n"
            "variant { name: \"a\" privileged { classes: SIX } policy { speed_control_stop_mps: 2 } }",
            "s.textproto:8:58: field variant[0].policy.speed_control_stop_mps: is for the target "
            "speed of speed_control"},
           {"policy { iterations: 1 batch: 1 }\n"
            "variant { name: \"a\" privileged { classes: SIX } policy { backbone: \"resnet50\" } }",
            "field variant[0].policy.backbone: \"resnet50\" is not a backbone"},
           {"policy { iterations: 1 batch: 1 }\n"
            "variant { name: \"a\" privileged { classes: SIX } policy { target_speed_quantile: 1.5 "
            "speed_control: true } }",
            "field variant[0].policy.target_speed_quantile: must be in (0, 1)"},
       }) {
    auto r = ParseStudySpec(head + policies + "\n", "s.textproto");
    ASSERT_FALSE(r.ok()) << policies;
    EXPECT_NE(r.status().message().find(expect), std::string::npos) << r.status().message();
  }
  // The study's stop threshold holds for the variant that turns speed control on; the study's
  // own error is told once, at the study's field.
  auto ok = ParseStudySpec(head +
                               "policy { iterations: 1 batch: 1 }\n"
                               "variant { name: \"a\" privileged { classes: SIX } policy { "
                               "speed_control: true speed_control_stop_mps: 2 } }\n",
                           "s.textproto");
  EXPECT_TRUE(ok.ok()) << ok.status().ToString();
  auto once = ParseStudySpec(head +
                                 "policy { iterations: 0 batch: 1 }\n"
                                 "variant { name: \"a\" privileged { classes: SIX } policy { "
                                 "speed_control: true } }\n",
                             "s.textproto");
  ASSERT_FALSE(once.ok());
  const std::string m(once.status().message());
  EXPECT_NE(m.find("field policy.iterations: must be > 0"), std::string::npos) << m;
  EXPECT_EQ(m.find("variant[0].policy.iterations"), std::string::npos) << m;
}

}  // namespace
}  // namespace vabs::coordinator
