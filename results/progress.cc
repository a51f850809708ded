// Running jobs joined with their latest committed progress.
#include "results/progress.h"

#include <string>

namespace vabs::results {

Result<nlohmann::json> ReadRunningJobs(Db& db, int64_t study_id, int64_t limit) {
  VABS_ASSIGN_OR_RETURN(const int64_t has_table,
                        db.QueryInt("SELECT count(*) FROM sqlite_master WHERE type = 'table'"
                                    " AND name = 'job_progress'"));
  // A row of an earlier attempt is not this attempt's progress.
  const std::string progress =
      has_table > 0
          ? "p.step, p.total_steps, p.loss, p.samples_per_s, p.eta_s,"
            " (julianday('now') - julianday(p.updated_at)) * 86400.0"
            " FROM jobs j LEFT JOIN job_progress p ON p.job_id = j.id AND p.attempt = j.attempts"
          : "NULL, NULL, NULL, NULL, NULL, NULL FROM jobs j";
  // Schema v7 (which has job_progress) records when an attempt began to run on its worker;
  // before it, every leased job reads as started.
  VABS_ASSIGN_OR_RETURN(const int64_t has_start,
                        db.QueryInt("SELECT count(*) FROM pragma_table_info('jobs')"
                                    " WHERE name = 'run_started_at'"));
  const std::string started =
      has_start > 0 ? "j.run_started_at IS NOT NULL OR p.step IS NOT NULL" : "1";
  VABS_ASSIGN_OR_RETURN(
      Statement q,
      db.Prepare("SELECT j.key, j.stage, j.variant, j.training_seed, coalesce(j.worker, ''),"
                 " j.attempts, (" + started + "), " +
                 progress +
                 " WHERE j.state = 'running' AND (?1 = 0 OR j.key IN"
                 " (SELECT job_key FROM study_jobs WHERE study_id = ?1))"
                 " ORDER BY j.id LIMIT ?2"));
  q.Bind(1, study_id).Bind(2, limit);
  nlohmann::json out = nlohmann::json::array();
  auto number = [&](int c) -> nlohmann::json {
    return q.ColumnIsNull(c) ? nlohmann::json(nullptr) : nlohmann::json(q.ColumnDouble(c));
  };
  auto integer = [&](int c) -> nlohmann::json {
    return q.ColumnIsNull(c) ? nlohmann::json(nullptr) : nlohmann::json(q.ColumnInt(c));
  };
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, q.Step());
    if (!row) break;
    out.push_back({{"key", q.ColumnText(0)},
                   {"stage", q.ColumnText(1)},
                   {"variant", q.ColumnText(2)},
                   {"training_seed", integer(3)},
                   {"worker", q.ColumnText(4)},
                   {"attempt", q.ColumnInt(5)},
                   {"started", q.ColumnInt(6) != 0},
                   {"step", integer(7)},
                   {"total_steps", integer(8)},
                   {"loss", number(9)},
                   {"samples_per_s", number(10)},
                   {"eta_s", number(11)},
                   {"age_s", number(12)}});
  }
  return out;
}

}  // namespace vabs::results
