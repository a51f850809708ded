// The study's report (results/report.h): opening a study file for reading and putting its
// tables together; the tables are read in report_tables.cc and report_comparison.cc, and
// rendered in report_text.cc and report_html.cc.
#include "results/report.h"

#include <cstdio>
#include <optional>

#include "results/report_tables.h"
#include "results/statistics.h"

namespace vabs::results {

std::string FormatRate(double value) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f", value);
  std::string s = buf;
  while (!s.empty() && s.back() == '0') s.pop_back();
  if (!s.empty() && s.back() == '.') s.pop_back();
  return s == "-0" ? "0" : s;
}

std::string Fixed2(double value) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f", value);
  return std::string(buf) == "-0.00" ? "0.00" : buf;
}

Result<std::unique_ptr<Db>> OpenStudyForReading(const std::string& path) {
  OpenOptions options;
  options.read_only = true;
  VABS_ASSIGN_OR_RETURN(std::unique_ptr<Db> db, Db::Open(path, options));
  VABS_ASSIGN_OR_RETURN(int version, SchemaVersion(*db));
  if (version == 0) {
    return Status::FailedPrecondition(path +
                                      ": not a vabs study file (no schema_version "
                                      "table); check the path");
  }
  if (version < kSchemaVersion) {
    return Status::FailedPrecondition(
        path + ": schema version " + std::to_string(version) + " is older than this vabs (" +
        std::to_string(kSchemaVersion) + "); upgrade it with `vabs report --upgrade " + path +
        "` (with no coordinator running on it)");
  }
  VABS_RETURN_IF_ERROR(RegisterStatisticsFunctions(*db));
  // The views group and sort whole tables: keep their temporaries in memory, not temp files.
  VABS_RETURN_IF_ERROR(db->Exec("PRAGMA temp_store=MEMORY; PRAGMA cache_size=-65536;"));
  return db;
}

Result<std::string> StudyNames(Db& db) {
  std::string names;
  VABS_ASSIGN_OR_RETURN(Statement st, db.Prepare("SELECT name FROM studies ORDER BY id"));
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    if (!names.empty()) names += ", ";
    names += st.ColumnText(0);
  }
  return names;
}

Result<Report> BuildReport(Db& db) {
  VABS_RETURN_IF_ERROR(RegisterStatisticsFunctions(db));  // idempotent
  Report report;
  VABS_ASSIGN_OR_RETURN(report.study, StudyNames(db));
  VABS_ASSIGN_OR_RETURN(std::vector<std::string> variants, VariantOrder(db));
  VABS_ASSIGN_OR_RETURN(std::vector<StatsRow> stats, ReadSeedStats(db));
  VABS_ASSIGN_OR_RETURN(Table table1, BuildTableI(db));
  report.tables.push_back(std::move(table1));
  VABS_ASSIGN_OR_RETURN(std::vector<Table> table2, BuildTableII(db, variants, stats));
  for (auto& t : table2) report.tables.push_back(std::move(t));
  // Every variant against the study's first (the paper's baseline row).
  VABS_ASSIGN_OR_RETURN(auto seed_values, ReadSeedValues(db));
  for (size_t i = 1; i < variants.size(); ++i) {
    report.tables.push_back(ComparisonTable(variants[i], variants[0], seed_values));
  }
  VABS_ASSIGN_OR_RETURN(std::optional<Table> decisions, BuildSeedDecisions(db));
  if (decisions) report.tables.push_back(std::move(*decisions));
  VABS_ASSIGN_OR_RETURN(Table table3, BuildTableIII(db, variants));
  report.tables.push_back(std::move(table3));
  report.tables.push_back(BuildBreakdown(variants, stats, &report.bars));
  VABS_ASSIGN_OR_RETURN(Table perception, BuildPerception(db, variants));
  report.tables.push_back(std::move(perception));
  VABS_ASSIGN_OR_RETURN(std::optional<Table> schedule, BuildSchedule(db));
  if (schedule) report.tables.push_back(std::move(*schedule));
  VABS_ASSIGN_OR_RETURN(report.curves, ReadCurves(db));
  return report;
}

}  // namespace vabs::results
