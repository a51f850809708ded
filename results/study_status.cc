// Status queries over the study file.
#include "results/study_status.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <optional>
#include <vector>

#include "results/db.h"
#include "results/progress.h"
#include "results/schedule.h"

namespace vabs::results {
namespace {

// The failures listed by name; the rest are counted (failures_total).
constexpr int kListedFailures = 10;

// Who serves the file: a coordinator holds an exclusive flock on <db>.lock for its whole life
// (StateStore::Open). A shared lock that succeeds here means nobody holds it; it is dropped at
// once.
nlohmann::json CoordinatorHolding(const std::string& db_path) {
  const std::string lock_path = db_path + ".lock";
  nlohmann::json out = {{"lock_file", lock_path}, {"running", false}, {"pid", nullptr}};
  const int fd = ::open(lock_path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return out;  // no lock file: no coordinator ever ran here, or it was removed
  if (::flock(fd, LOCK_SH | LOCK_NB) == 0) {
    ::flock(fd, LOCK_UN);
  } else {
    out["running"] = true;
    char pid[32] = {};
    const ssize_t n = ::pread(fd, pid, sizeof(pid) - 1, 0);
    if (n > 0) out["pid"] = std::atoll(pid);
  }
  ::close(fd);
  return out;
}

// Runs `sql`, with the study id as ?1 if given, and calls `row(statement)` for every row.
template <typename F>
Status ForEachRow(Db& db, const std::string& sql, std::optional<int64_t> study_id, F row) {
  VABS_ASSIGN_OR_RETURN(auto q, db.Prepare(sql));
  if (study_id) q.Bind(1, *study_id);
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool more, q.Step());
    if (!more) return Status::Ok();
    row(q);
  }
}

// s["jobs"] (counts by state, and all attempts) and s["stages"] (counts by stage and state).
Status ReadJobCounts(Db& db, int64_t study_id, nlohmann::json& s) {
  nlohmann::json jobs = {{"pending", 0}, {"running", 0}, {"done", 0}, {"failed", 0}, {"total", 0}};
  nlohmann::json stages = nlohmann::json::object();
  int64_t attempts = 0;
  VABS_RETURN_IF_ERROR(ForEachRow(
      db,
      "SELECT j.stage, j.state, count(*), sum(j.attempts) FROM jobs j"
      " JOIN study_jobs s ON s.job_key = j.key WHERE s.study_id = ?1"
      " GROUP BY j.stage, j.state ORDER BY min(j.rowid)",
      study_id, [&](Statement& q) {
        const std::string stage = q.ColumnText(0), state = q.ColumnText(1);
        const int64_t n = q.ColumnInt(2);
        attempts += q.ColumnInt(3);
        jobs[state] = jobs[state].get<int64_t>() + n;
        jobs["total"] = jobs["total"].get<int64_t>() + n;
        if (!stages.contains(stage)) {
          stages[stage] = {{"pending", 0}, {"running", 0}, {"done", 0}, {"failed", 0}};
        }
        stages[stage][state] = n;
      }));
  jobs["attempts"] = attempts;
  s["jobs"] = jobs;
  s["stages"] = stages;
  return Status::Ok();
}

// s["failures"] (the first kListedFailures) and s["failures_total"].
Status ReadFailures(Db& db, int64_t study_id, nlohmann::json& s) {
  nlohmann::json failures = nlohmann::json::array();
  VABS_RETURN_IF_ERROR(ForEachRow(
      db,
      "SELECT j.key, j.stage, coalesce(j.error, '') FROM jobs j"
      " JOIN study_jobs s ON s.job_key = j.key WHERE s.study_id = ?1"
      " AND j.state = 'failed' ORDER BY j.rowid LIMIT " + std::to_string(kListedFailures),
      study_id, [&](Statement& q) {
        failures.push_back(
            {{"key", q.ColumnText(0)}, {"stage", q.ColumnText(1)}, {"error", q.ColumnText(2)}});
      }));
  s["failures"] = failures;
  s["failures_total"] = 0;
  return ForEachRow(db,
                    "SELECT count(*) FROM jobs j JOIN study_jobs s ON s.job_key = j.key"
                    " WHERE s.study_id = ?1 AND j.state = 'failed'",
                    study_id, [&](Statement& q) { s["failures_total"] = q.ColumnInt(0); });
}

// s["resumed"]: jobs whose last attempt resumed from an earlier attempt's checkpoint.
Status ReadResumed(Db& db, int64_t study_id, nlohmann::json& s) {
  nlohmann::json resumed = nlohmann::json::array();
  VABS_RETURN_IF_ERROR(ForEachRow(
      db,
      "SELECT j.key, j.stage, m.value FROM jobs j JOIN study_jobs s ON"
      " s.job_key = j.key JOIN job_metrics m ON m.job_key = j.key WHERE"
      " s.study_id = ?1 AND m.name = 'resumed_from' AND m.value > 0"
      " ORDER BY j.rowid",
      study_id, [&](Statement& q) {
        resumed.push_back({{"key", q.ColumnText(0)},
                           {"stage", q.ColumnText(1)},
                           {"resumed_from", q.ColumnInt(2)}});
      }));
  s["resumed"] = resumed;
  return Status::Ok();
}

// {first column: second column} over every row of `sql` (no parameters).
Result<nlohmann::json> Counts(Db& db, const char* sql) {
  nlohmann::json out = nlohmann::json::object();
  VABS_RETURN_IF_ERROR(ForEachRow(db, sql, std::nullopt, [&](Statement& q) {
    out[q.ColumnText(0)] = q.ColumnInt(1);
  }));
  return out;
}

}  // namespace

Result<nlohmann::json> ReadStudyStatus(const std::string& db_path) {
  struct stat st;
  if (::stat(db_path.c_str(), &st) != 0) {
    return Status::NotFound(db_path + ": no such study file; pass the --db of a study run");
  }
  OpenOptions open;
  open.read_only = true;
  VABS_ASSIGN_OR_RETURN(auto db, Db::Open(db_path, open));
  nlohmann::json out;
  out["db"] = db_path;
  out["studies"] = nlohmann::json::array();
  // Makespan against its lower bound, for the studies that finished.
  VABS_ASSIGN_OR_RETURN(std::vector<ScheduleSummary> schedules, ReadScheduleSummaries(*db));
  std::vector<nlohmann::json> studies;
  VABS_RETURN_IF_ERROR(ForEachRow(
      *db, "SELECT id, name, coalesce(finished_at, '') FROM studies ORDER BY id", std::nullopt,
      [&](Statement& q) {
        studies.push_back({{"id", q.ColumnInt(0)},
                           {"name", q.ColumnText(1)},
                           {"finished", !q.ColumnText(2).empty()},
                           {"finished_at", q.ColumnText(2)}});
      }));
  for (nlohmann::json& s : studies) {
    const int64_t id = s["id"].get<int64_t>();
    s.erase("id");
    VABS_RETURN_IF_ERROR(ReadJobCounts(*db, id, s));
    VABS_RETURN_IF_ERROR(ReadFailures(*db, id, s));
    s["schedule"] = nullptr;
    for (const auto& schedule : schedules) {
      if (schedule.study == s["name"]) s["schedule"] = ScheduleJson(schedule);
    }
    VABS_RETURN_IF_ERROR(ReadResumed(*db, id, s));
    VABS_ASSIGN_OR_RETURN(s["running"], ReadRunningJobs(*db, id));
    out["studies"].push_back(s);
  }
  VABS_ASSIGN_OR_RETURN(out["workers"],
                        Counts(*db, "SELECT state, count(*) FROM workers GROUP BY state"));
  VABS_ASSIGN_OR_RETURN(out["protocol_events"],
                        Counts(*db, "SELECT kind, count FROM protocol_events"));
  out["coordinator"] = CoordinatorHolding(db_path);
  return out;
}

}  // namespace vabs::results
