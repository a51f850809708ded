// The study's traffic parameters: reckless_share reaches the collect and evaluate
// jobs, and a share outside [0, 1] is refused naming the field.
#include <gtest/gtest.h>

#include "coordinator/study_plan.h"

namespace vabs::coordinator {
namespace {

const char* kBase =
    "name: \"x\"\nseed: 1\n"
    "collect { town: \"Town01\" weathers: [1] control_frames: 10 }\n"
    "evaluate { town: \"Town02\" weathers: [10] routes: 2 repetitions: 1 }\n"
    "densities: [EMPTY]\ntraining_seeds: [1]\npolicy { iterations: 1 batch: 1 }\n"
    "variant { name: \"rgb\" rgb {} }\n";

std::string With(const std::string& find, const std::string& replace) {
  std::string text = kBase;
  text.replace(text.find(find), find.size(), replace);
  return text;
}

TEST(StudyTraffic, RecklessShareOutsideZeroToOneIsRefused) {
  for (const auto& [text, field] :
       {std::pair{With("repetitions: 1", "repetitions: 1 reckless_share: 1.5"), "evaluate.reckless_share"},
        std::pair{With("control_frames: 10", "control_frames: 10 reckless_share: -0.1"), "collect.reckless_share"}}) {
    auto r = ParseStudySpec(text + "synthetic { kind: NOOP }\n", "s.textproto");
    ASSERT_FALSE(r.ok()) << text;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find(field), std::string::npos) << "got: " << r.status().message();
  }
}

TEST(StudyTraffic, RecklessShareReachesTheJobsAndZeroKeepsTheKeys) {
  auto base = ParseStudySpec(std::string(kBase), "s.textproto");
  auto set = ParseStudySpec(With("repetitions: 1", "repetitions: 1 reckless_share: 0.25"), "s.textproto");
  ASSERT_TRUE(base.ok()) << base.status().ToString();
  ASSERT_TRUE(set.ok()) << set.status().ToString();
  const auto jobs = PlanStudy(*set), base_jobs = PlanStudy(*base);
  int evaluations = 0;
  for (const auto& j : jobs)
    if (j.kind() == proto::EVALUATE) {
      EXPECT_DOUBLE_EQ(j.evaluate().reckless_share(), 0.25);
      ++evaluations;
    }
  EXPECT_GT(evaluations, 0);
  // 0 (the default) is not serialised: the keys of studies that do not set it are unchanged,
  // and setting it changes the evaluation keys.
  ASSERT_EQ(jobs.size(), base_jobs.size());
  for (size_t k = 0; k < jobs.size(); ++k)
    if (jobs[k].kind() == proto::EVALUATE) EXPECT_NE(jobs[k].key(), base_jobs[k].key());
}

}  // namespace
}  // namespace vabs::coordinator
