// Makespan against its lower bound, from the study file's jobs, edges and workers.
#include "results/schedule.h"

#include <algorithm>
#include <cstdio>
#include <ctime>
#include <map>
#include <unordered_map>

namespace vabs::results {
namespace {

struct JobTimes {
  std::string stage;
  bool ran = false;
  double wall_s = 0.0;
  std::vector<size_t> inputs;
};

// The jobs of one study with their measured times, in the file's row order.
struct StudyJobs {
  std::vector<JobTimes> jobs;
  std::unordered_map<std::string, size_t> index;   // job key -> position in `jobs`
  std::optional<double> first_start, last_finish;  // over the jobs that ran in this file
};

// Reads the study's jobs; those that ran here count into s->jobs_run and s->job_seconds.
// Corruption on a job whose times do not parse.
Result<StudyJobs> ReadJobTimes(Db& db, int64_t study_id, ScheduleSummary* s) {
  StudyJobs out;
  VABS_ASSIGN_OR_RETURN(
      Statement q,
      db.Prepare("SELECT j.key, j.stage, j.state, coalesce(j.worker, ''),"
                 " coalesce(j.started_at, ''), coalesce(j.finished_at, ''), coalesce(j.wall_s, 0)"
                 " FROM jobs j JOIN study_jobs s ON s.job_key = j.key WHERE s.study_id = ?1"));
  q.Bind(1, study_id);
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, q.Step());
    if (!row) break;
    JobTimes job;
    job.stage = q.ColumnText(1);
    // Imported results ran before this study (or in another): they take no time here.
    job.ran = q.ColumnText(2) == "done" && q.ColumnText(3) != "artifact-store" &&
              !q.ColumnText(4).empty();
    if (job.ran) {
      const auto start = ParseIsoSeconds(q.ColumnText(4));
      const auto finish = ParseIsoSeconds(q.ColumnText(5));
      if (!start || !finish) {
        return Status::Corruption(db.path() + ": job " + q.ColumnText(0).substr(0, 12) +
                                  " has malformed times \"" + q.ColumnText(4) + "\" / \"" +
                                  q.ColumnText(5) + "\"");
      }
      job.wall_s = q.ColumnDouble(6);
      out.first_start = std::min(out.first_start.value_or(*start), *start);
      out.last_finish = std::max(out.last_finish.value_or(*finish), *finish);
      ++s->jobs_run;
      s->job_seconds += job.wall_s;
    }
    out.index.emplace(q.ColumnText(0), out.jobs.size());
    out.jobs.push_back(std::move(job));
  }
  return out;
}

// An earlier attempt (lost, preempted, failed) may have started before the last one: moves
// `first_start` back to the study's first attempt.
Status IncludeEarlierAttempts(Db& db, int64_t study_id, std::optional<double>* first_start) {
  VABS_ASSIGN_OR_RETURN(
      Statement attempts,
      db.Prepare("SELECT min(a.started_at) FROM job_attempts a JOIN jobs j ON j.id = a.job_id"
                 " JOIN study_jobs s ON s.job_key = j.key WHERE s.study_id = ?1"));
  attempts.Bind(1, study_id);
  VABS_ASSIGN_OR_RETURN(bool has_attempt, attempts.Step());
  if (has_attempt && !attempts.ColumnIsNull(0)) {
    if (auto t = ParseIsoSeconds(attempts.ColumnText(0))) {
      *first_start = std::min(**first_start, *t);
    }
  }
  return Status::Ok();
}

// Fills each job's inputs from job_inputs (edges to jobs outside the study are left out).
Status ReadInputs(Db& db, int64_t study_id, StudyJobs* study) {
  VABS_ASSIGN_OR_RETURN(Statement edges,
                        db.Prepare("SELECT i.job_key, i.input_key FROM job_inputs i JOIN "
                                   "study_jobs s ON s.job_key = i.job_key WHERE s.study_id = ?1"));
  edges.Bind(1, study_id);
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, edges.Step());
    if (!row) break;
    auto job = study->index.find(edges.ColumnText(0));
    auto input = study->index.find(edges.ColumnText(1));
    if (job != study->index.end() && input != study->index.end()) {
      study->jobs[job->second].inputs.push_back(input->second);
    }
  }
  return Status::Ok();
}

// The longest input-to-dependent chain by measured time, into s->critical_path_s and the
// stages of its jobs that ran into s->critical_path. Corruption (naming `db_path` and the
// study) if the edges have a cycle.
Status FindCriticalPath(const std::vector<JobTimes>& jobs, const std::string& db_path,
                        ScheduleSummary* s) {
  // Longest path by measured time, in topological order (Kahn): the file's row order need not
  // be one when jobs are shared with another study.
  std::vector<std::vector<size_t>> dependents(jobs.size());
  std::vector<int> waiting(jobs.size(), 0);
  for (size_t i = 0; i < jobs.size(); ++i) {
    for (size_t in : jobs[i].inputs) dependents[in].push_back(i);
    waiting[i] = static_cast<int>(jobs[i].inputs.size());
  }
  std::vector<size_t> order;
  for (size_t i = 0; i < jobs.size(); ++i) {
    if (waiting[i] == 0) order.push_back(i);
  }
  std::vector<double> path(jobs.size(), 0.0);
  std::vector<int64_t> previous(jobs.size(), -1);
  for (size_t k = 0; k < order.size(); ++k) {
    const size_t i = order[k];
    path[i] += jobs[i].ran ? jobs[i].wall_s : 0.0;
    for (size_t d : dependents[i]) {
      if (path[i] > path[d]) {
        path[d] = path[i];
        previous[d] = static_cast<int64_t>(i);
      }
      if (--waiting[d] == 0) order.push_back(d);
    }
  }
  if (order.size() != jobs.size()) {
    return Status::Corruption(db_path + ": the job_inputs of study " + s->study +
                              " have a cycle; the file was not written by a vabs coordinator");
  }
  int64_t end = static_cast<int64_t>(std::max_element(path.begin(), path.end()) - path.begin());
  s->critical_path_s = path[end];
  for (int64_t i = end; i >= 0; i = previous[i]) {
    if (jobs[i].ran) s->critical_path.push_back(jobs[i].stage);
  }
  std::reverse(s->critical_path.begin(), s->critical_path.end());
  return Status::Ok();
}

// Worker threads: the most registered at one moment between `first_start` and `last_finish`
// (a replaced worker process does not add capacity); at least 1.
Result<int> PeakWorkerThreads(Db& db, double first_start, double last_finish) {
  VABS_ASSIGN_OR_RETURN(Statement workers,
                        db.Prepare("SELECT coalesce(threads, 1), first_seen, last_seen FROM "
                                   "workers"));
  std::vector<std::pair<double, int>> events;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, workers.Step());
    if (!row) break;
    const auto from = ParseIsoSeconds(workers.ColumnText(1));
    const auto to = ParseIsoSeconds(workers.ColumnText(2));
    if (!from || !to || *to < first_start || *from > last_finish) continue;
    const int threads = std::max<int>(1, static_cast<int>(workers.ColumnInt(0)));
    events.emplace_back(*from, threads);
    events.emplace_back(*to, -threads);
  }
  // At one instant, departures before arrivals: a worker replacing another adds nothing.
  std::sort(events.begin(), events.end(), [](const auto& a, const auto& b) {
    return a.first != b.first ? a.first < b.first : a.second < b.second;
  });
  int threads = 0, peak = 0;
  for (const auto& [t, delta] : events) {
    threads += delta;
    peak = std::max(peak, threads);
  }
  return std::max(1, peak);
}

// The schedule summary of one study; none if no job of it ran in this file.
Result<std::optional<ScheduleSummary>> ReadOne(Db& db, int64_t study_id, const std::string& name) {
  ScheduleSummary s;
  s.study = name;
  VABS_ASSIGN_OR_RETURN(StudyJobs study, ReadJobTimes(db, study_id, &s));
  if (s.jobs_run == 0) return std::optional<ScheduleSummary>();
  VABS_RETURN_IF_ERROR(IncludeEarlierAttempts(db, study_id, &study.first_start));
  s.makespan_s = *study.last_finish - *study.first_start;
  VABS_RETURN_IF_ERROR(ReadInputs(db, study_id, &study));
  VABS_RETURN_IF_ERROR(FindCriticalPath(study.jobs, db.path(), &s));
  VABS_ASSIGN_OR_RETURN(s.worker_threads,
                        PeakWorkerThreads(db, *study.first_start, *study.last_finish));
  s.work_bound_s = s.job_seconds / s.worker_threads;
  s.lower_bound_s = std::max(s.work_bound_s, s.critical_path_s);
  s.ratio = s.lower_bound_s > 0 ? s.makespan_s / s.lower_bound_s : 0.0;
  return std::optional<ScheduleSummary>(std::move(s));
}

}  // namespace

std::optional<double> ParseIsoSeconds(const std::string& iso) {
  std::tm tm = {};
  int consumed = 0;
  if (std::sscanf(iso.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d%n", &tm.tm_year, &tm.tm_mon, &tm.tm_mday,
                  &tm.tm_hour, &tm.tm_min, &tm.tm_sec, &consumed) != 6 ||
      consumed != 19) {
    return std::nullopt;
  }
  tm.tm_year -= 1900;
  tm.tm_mon -= 1;
  double fraction = 0.0;
  size_t pos = 19;
  if (pos < iso.size() && iso[pos] == '.') {
    double scale = 0.1;
    for (++pos; pos < iso.size() && iso[pos] >= '0' && iso[pos] <= '9'; ++pos) {
      fraction += (iso[pos] - '0') * scale;
      scale /= 10;
    }
  }
  if (pos + 1 != iso.size() || iso[pos] != 'Z') return std::nullopt;
  return static_cast<double>(timegm(&tm)) + fraction;
}

Result<std::vector<ScheduleSummary>> ReadScheduleSummaries(Db& db) {
  std::vector<std::pair<int64_t, std::string>> studies;
  {
    VABS_ASSIGN_OR_RETURN(
        Statement q,
        db.Prepare("SELECT id, name FROM studies WHERE finished_at IS NOT NULL ORDER BY id"));
    while (true) {
      VABS_ASSIGN_OR_RETURN(bool row, q.Step());
      if (!row) break;
      studies.emplace_back(q.ColumnInt(0), q.ColumnText(1));
    }
  }
  std::vector<ScheduleSummary> out;
  for (const auto& [id, name] : studies) {
    VABS_ASSIGN_OR_RETURN(std::optional<ScheduleSummary> s, ReadOne(db, id, name));
    if (s) out.push_back(std::move(*s));
  }
  return out;
}

nlohmann::json ScheduleJson(const ScheduleSummary& s) {
  return {{"study", s.study},
          {"jobs_run", s.jobs_run},
          {"makespan_s", s.makespan_s},
          {"job_seconds", s.job_seconds},
          {"worker_threads", s.worker_threads},
          {"work_bound_s", s.work_bound_s},
          {"critical_path_s", s.critical_path_s},
          {"critical_path", s.critical_path},
          {"lower_bound_s", s.lower_bound_s},
          {"ratio", s.ratio}};
}

}  // namespace vabs::results
