// Table I from a study spec: results::AnnotationCostOf per variant, the paper's rows after.
#include "results/cost_table.h"

#include <cstdio>

#include "results/statistics.h"

namespace vabs::results {
namespace {

std::string Hours(double h) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", h);
  return buf;
}

std::vector<std::string> Cells(const AnnotationCost& c) {
  return {c.variant, c.kind, std::to_string(c.classes), std::to_string(c.images),
          FormatRate(c.seconds_per_unit), Hours(c.hours)};
}

nlohmann::json Record(const AnnotationCost& c) {
  return {{"variant", c.variant},
          {"kind", c.kind},
          {"classes", c.classes},
          {"images", c.images},
          {"seconds_per_image_class", c.seconds_per_unit},
          {"hours", c.hours}};
}

}  // namespace

Result<Report> BuildCostReport(const proto::StudySpec& spec, const std::string& source) {
  Report report;
  report.study = spec.name();
  Table study;
  study.id = "cost";
  study.title = "Table I: annotation cost of the variants of " + source;
  study.headers = {"Variant", "Kind", "Classes", "Labeled images", "s / image / class",
                   "Cost (hours)"};
  study.note = "Fine masks 300 s per image per class, boxes / coarse polygons 20 s "
               "(Zlateski et al.); rgb and privileged variants need no labels.";
  for (const auto& v : spec.variant()) {
    auto c = AnnotationCostOf(v);
    if (!c.ok()) return c.status().WithContext(source);
    study.rows.push_back(Cells(*c));
    study.records.push_back(Record(*c));
  }
  Table paper;
  paper.id = "cost_paper";
  paper.title = "Table I of the paper (reference)";
  paper.headers = {"Variant", "Kind", "Classes", "Labeled images", "s / image / class",
                   "Cost (hours)", "Paper (hours)"};
  paper.note = "The paper prints its costs rounded.";
  const auto rows = PaperTableI();
  for (size_t i = 0; i < rows.size(); ++i) {
    auto cells = Cells(rows[i]);
    cells.push_back(FormatRate(kPaperTableIPrintedHours[i]));
    paper.rows.push_back(std::move(cells));
    auto record = Record(rows[i]);
    record["paper_hours"] = kPaperTableIPrintedHours[i];
    paper.records.push_back(std::move(record));
  }
  report.tables.push_back(std::move(study));
  report.tables.push_back(std::move(paper));
  return report;
}

}  // namespace vabs::results
