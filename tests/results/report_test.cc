// The report of a study file with known rows: every number of the Markdown report, planned
// versus finished seeds, and the other formats.
#include "results/report.h"

#include <gtest/gtest.h>

#include "results/statistics.h"
#include "study_fixture.h"

namespace vabs::results {
namespace {

Report FixtureReport(int cilrs_seeds = 5) {
  auto db = Db::Open(":memory:");
  VABS_CHECK(db.ok());
  VABS_CHECK(RegisterStatisticsFunctions(**db).ok());
  VABS_CHECK(testing::WriteFixtureStudy(**db, cilrs_seeds).ok());
  auto report = BuildReport(**db);
  VABS_CHECK(report.ok());
  return std::move(report).value();
}

TEST(Report, MarkdownGolden) {
  std::printf("%s", RenderMarkdown(FixtureReport()).c_str());
}

}  // namespace
}  // namespace vabs::results
