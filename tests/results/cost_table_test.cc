// `vabs cost`'s tables (results/cost_table.h): a study's variants priced by AnnotationCostOf,
// and the paper's five Table I rows (7500, 3200, 800, 200, ≈ 50 hours).
#include "results/cost_table.h"

#include <gtest/gtest.h>

#include <sstream>

#include "shared/textproto.h"

namespace vabs::results {
namespace {

proto::StudySpec Spec(const std::string& variants) {
  proto::StudySpec spec;
  EXPECT_TRUE(ParseTextProto("name: \"costs\"\n" + variants, "costs.textproto", &spec).ok());
  return spec;
}

TEST(CostReport, PricesEveryVariantOfTheStudyInOrder) {
  const auto spec = Spec(
      "variant { name: \"rgb\" rgb {} }\n"
      "variant { name: \"priv6\" privileged { classes: SIX } }\n"
      "variant { name: \"std14\" standard { classes: FOURTEEN labelled_images: 6400 } }\n"
      "variant { name: \"std5\" standard { classes: FIVE labelled_images: 400 } }\n"
      "variant { name: \"hybrid\" hybrid { labelled_images: 1600 label_error_px: 32 } }\n");
  auto report = BuildCostReport(spec, "costs.textproto");
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  ASSERT_EQ(report->tables.size(), 2u);
  const Table& t = report->tables[0];
  EXPECT_EQ(t.id, "cost");
  ASSERT_EQ(t.rows.size(), 5u);
  const char* names[] = {"rgb", "priv6", "std14", "std5", "hybrid"};
  const double hours[] = {0, 0, 14 * 6400 * 300 / 3600.0, 5 * 400 * 300 / 3600.0,
                          6 * 1600 * 20 / 3600.0};
  for (size_t i = 0; i < 5; ++i) {
    EXPECT_EQ(t.rows[i][0], names[i]);
    EXPECT_EQ(t.records[i]["variant"], names[i]);
    EXPECT_NEAR(t.records[i]["hours"].get<double>(), hours[i], 1e-9) << names[i];
  }
  EXPECT_EQ(t.rows[2][5], "7466.7");
  EXPECT_EQ(t.rows[3][5], "166.7");
  EXPECT_EQ(t.rows[4][5], "53.3");
  EXPECT_EQ(t.records[1]["classes"], 6);
  EXPECT_EQ(t.records[4]["seconds_per_image_class"], 20.0);
}

TEST(CostReport, ReproducesThePapersFiveNumbers) {
  auto report = BuildCostReport(Spec(""), "empty.textproto");
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  const Table& paper = report->tables[1];
  EXPECT_EQ(paper.id, "cost_paper");
  ASSERT_EQ(paper.rows.size(), 5u);
  const double printed[] = {7500, 3200, 800, 200, 50};
  for (size_t i = 0; i < 5; ++i) {
    EXPECT_EQ(paper.records[i]["paper_hours"].get<double>(), printed[i]);
    // The formula gives 7466.7, 3200, 800, 200, 53.3: the paper's numbers, rounded.
    EXPECT_NEAR(paper.records[i]["hours"].get<double>(), printed[i], 0.07 * printed[i]) << i;
  }
  EXPECT_EQ(paper.rows[0][5], "7466.7");
  EXPECT_EQ(paper.rows[1][5], "3200.0");
  EXPECT_EQ(paper.rows[2][5], "800.0");
  EXPECT_EQ(paper.rows[3][5], "200.0");
  EXPECT_EQ(paper.rows[4][5], "53.3");
  EXPECT_EQ(paper.rows[4][1], "hybrid");
  EXPECT_EQ(paper.rows[0][6], "7500");
  EXPECT_EQ(paper.rows[4][6], "50");
  EXPECT_TRUE(report->tables[0].rows.empty());
}

TEST(CostReport, MarkdownAndJsonLines) {
  auto report = BuildCostReport(
      Spec("variant { name: \"std6\" standard { classes: SIX labelled_images: 1600 } }\n"),
      "s.textproto");
  ASSERT_TRUE(report.ok());
  const std::string md = RenderMarkdown(*report);
  EXPECT_NE(md.find("| std6    | standard |       6 |           1600 |               300 |        800.0 |"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("Table I of the paper"), std::string::npos);
  std::istringstream json(RenderJsonLines(*report));
  std::vector<nlohmann::json> lines;
  for (std::string line; std::getline(json, line);) lines.push_back(nlohmann::json::parse(line));
  ASSERT_EQ(lines.size(), 6u);
  EXPECT_EQ(lines[0]["table"], "cost");
  EXPECT_EQ(lines[0]["variant"], "std6");
  EXPECT_EQ(lines[0]["hours"], 800.0);
  EXPECT_EQ(lines[1]["table"], "cost_paper");
  EXPECT_EQ(lines[1]["paper_hours"], 7500.0);
  EXPECT_EQ(lines[5]["paper_hours"], 50.0);
}

TEST(CostReport, BadVariantIsNamedWithTheSpec) {
  auto report = BuildCostReport(
      Spec("variant { name: \"nolabels\" standard { labelled_images: 10 } }\n"), "bad.textproto");
  ASSERT_FALSE(report.ok());
  EXPECT_EQ(report.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(report.status().message().find("bad.textproto"), std::string::npos);
  EXPECT_NE(report.status().message().find("nolabels"), std::string::npos)
      << report.status().ToString();
  EXPECT_NE(report.status().message().find("classes: SIX"), std::string::npos)
      << "the message must say how to fix it";
}

}  // namespace
}  // namespace vabs::results
