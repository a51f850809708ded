// Queries of the coordinator's planners over the study file.
#include "results/study_queries.h"

#include "results/db.h"

namespace vabs::results {

Result<std::vector<SeedDecisionRow>> LoadSeedDecisions(Db& db, int64_t study_id) {
  VABS_ASSIGN_OR_RETURN(Statement q, db.Prepare("SELECT variant, training_seed FROM "
                                                "seed_decisions WHERE study_id = ?1 ORDER BY "
                                                "rowid"));
  q.Bind(1, study_id);
  std::vector<SeedDecisionRow> out;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, q.Step());
    if (!row) return out;
    SeedDecisionRow& d = out.emplace_back();
    d.variant = q.ColumnText(0);
    d.training_seed = static_cast<uint64_t>(q.ColumnInt(1));
  }
}

Status InsertSeedDecision(Db& db, int64_t study_id, const SeedDecisionRow& d) {
  VABS_ASSIGN_OR_RETURN(
      Statement insert,
      db.Prepare("INSERT INTO seed_decisions(study_id, variant, training_seed, ci95, target, "
                 "town, weather_split, density, seeds_finished, decided_at, message) VALUES "
                 "(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)"));
  insert.Bind(1, study_id).Bind(2, d.variant).Bind(3, d.training_seed);
  if (d.ci95) {
    insert.Bind(4, *d.ci95);
  } else {
    insert.BindNull(4);
  }
  insert.Bind(5, d.target).Bind(6, d.town).Bind(7, d.weather_split).Bind(8, d.density);
  insert.Bind(9, d.seeds_finished).Bind(10, d.decided_at).Bind(11, d.message);
  return insert.Run().WithContext("recording an adaptive seed decision");
}

Result<std::vector<SeedRate>> ReadSeedRates(Db& db, const std::string& variant) {
  VABS_ASSIGN_OR_RETURN(Statement q,
                        db.Prepare("SELECT town, weather_split, density, success FROM "
                                   "seed_rates WHERE variant = ?1 ORDER BY training_seed"));
  q.Bind(1, variant);
  std::vector<SeedRate> out;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, q.Step());
    if (!row) return out;
    out.push_back({q.ColumnText(0), q.ColumnText(1), q.ColumnText(2), q.ColumnDouble(3)});
  }
}

Result<std::vector<JobRun>> ReadJobRuns(Db& db) {
  VABS_ASSIGN_OR_RETURN(
      Statement q,
      db.Prepare("SELECT spec, state = 'done' AND coalesce(worker, '') != 'artifact-store',"
                 " coalesce(wall_s, 0) FROM jobs ORDER BY id"));
  std::vector<JobRun> out;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, q.Step());
    if (!row) return out;
    out.push_back({q.ColumnBlob(0), q.ColumnInt(1) != 0, q.ColumnDouble(2)});
  }
}

}  // namespace vabs::results
