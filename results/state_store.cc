// SQLite state of the coordinator: prepared statements, one batch transaction at a time.
#include "results/state_store.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <chrono>
#include <ctime>
#include <filesystem>

#include "results/db.h"
#include "results/statistics.h"
#include "shared/hash.h"
#include "shared/job_kinds.h"
#include "shared/textproto.h"

namespace vabs::results {

const char* JobStateName(JobState state) {
  switch (state) {
    case JobState::kPending:
      return "pending";
    case JobState::kRunning:
      return "running";
    case JobState::kDone:
      return "done";
    case JobState::kFailed:
      return "failed";
  }
  return "?";
}

std::string NowIso() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t t = std::chrono::system_clock::to_time_t(now);
  const int ms = static_cast<int>(
      std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000);
  std::tm tm;
  gmtime_r(&t, &tm);
  char buf[40];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%S", &tm);
  char out[48];
  std::snprintf(out, sizeof(out), "%s.%03dZ", buf, ms);
  return out;
}

struct StateStore::Statements {
  Statement running, started, attempt;
  Statement done, result, metric, artifact;
  Statement end_pending, end_failed;
  Statement blocked, imported, worker, event, spec;
  Statement episode, curve, perception, progress;
  // The savepoint around a result's rows: prepared once, as every result takes one.
  Statement savepoint, release, rollback_to;
};

namespace {

Result<Statement> Prep(Db& db, const char* sql) { return db.Prepare(sql); }

// The columns of a job_attempts row that say which attempt it is and when it ran (all but
// outcome ?7, error ?8 and wall_s ?11).
Statement& BindAttempt(Statement& st, int64_t id, const std::string& key, const Attempt& attempt,
                       const std::string& now) {
  st.Bind(1, id)
      .Bind(2, attempt.number)
      .Bind(3, attempt.worker)
      .Bind(4, attempt.lease_token)
      .Bind(5, attempt.started_at)
      .Bind(6, now)
      .Bind(9, key);
  if (attempt.run_started_at.empty()) return st.BindNull(10);
  return st.Bind(10, attempt.run_started_at);
}

}  // namespace

Result<std::unique_ptr<StateStore>> StateStore::Open(const std::string& db_path) {
  std::unique_ptr<StateStore> store(new StateStore());
  const std::string lock_path = db_path + ".lock";
  store->lock_fd_ = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (store->lock_fd_ < 0) {
    return Status::Unavailable(lock_path +
                               ": cannot create the coordinator lock file; check "
                               "that the folder of --db exists and is writable");
  }
  if (::flock(store->lock_fd_, LOCK_EX | LOCK_NB) != 0) {
    auto holder = ReadFile(lock_path);
    // Unavailable: the file is busy now (exit 1), not a wrong input like another study's file.
    return Status::Unavailable(
        db_path + ": another coordinator (pid " + (holder.ok() ? *holder : std::string("?")) +
        ") is serving this study file (lock " + lock_path + "); stop it first or use another --db");
  }
  const std::string pid = std::to_string(::getpid());
  if (::ftruncate(store->lock_fd_, 0) == 0) {
    (void)!::pwrite(store->lock_fd_, pid.data(), pid.size(), 0);
  }
  VABS_ASSIGN_OR_RETURN(store->db_, Db::Open(db_path));
  auto& db = *store->db_;
  // A bigger page cache saves re-reading index pages; rarer checkpoints batch their fsyncs.
  VABS_RETURN_IF_ERROR(db.Exec("PRAGMA cache_size=-32768; PRAGMA wal_autocheckpoint=4000;"));
  auto st = std::make_unique<Statements>();
#define VABS_PREP(field, sql) VABS_ASSIGN_OR_RETURN(st->field, Prep(db, sql))
  VABS_PREP(running,
            "UPDATE jobs SET state='running', attempts=?2, worker=?3, lease_token=?4, "
            "started_at=?5, run_started_at=NULL WHERE id=?1");
  VABS_PREP(started,
            "UPDATE jobs SET run_started_at=?3 WHERE id=?1 AND attempts=?2 AND state='running'");
  // wall_s: the result's measure (?11) or, without one, from run start to the end (0 if the
  // attempt never started).
  VABS_PREP(attempt,
            "INSERT OR REPLACE INTO job_attempts(job_id, attempt, worker, lease_token, started_at,"
            " ended_at, outcome, error, job_key, run_started_at, wall_s) VALUES (?1, ?2, ?3, ?4,"
            " ?5, ?6, ?7, ?8, ?9, ?10, coalesce(?11, CASE WHEN ?10 IS NULL THEN 0.0 ELSE"
            " max(0.0, (julianday(?6) - julianday(?10)) * 86400.0) END))");
  // A job's compute time is that of all its attempts (earlier ones lost, preempted, failed).
  VABS_PREP(done,
            "UPDATE jobs SET state='done', worker=?2, lease_token=NULL, finished_at=?3,"
            " wall_s=(SELECT sum(coalesce(wall_s, 0)) FROM job_attempts WHERE job_id=?1),"
            " error=NULL WHERE id=?1");
  VABS_PREP(
      result,
      "INSERT OR REPLACE INTO job_results(job_id, ok, digest, applied_seed, code_version,"
      " attempt, worker, wall_s, result, job_key) VALUES (?1, 1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)");
  VABS_PREP(metric, "INSERT OR REPLACE INTO job_metrics(job_key, name, value) VALUES (?1, ?2, ?3)");
  VABS_PREP(
      artifact,
      "INSERT OR REPLACE INTO artifacts(job_key, path, sha256, size) VALUES (?1, ?2, ?3, ?4)");
  VABS_PREP(end_pending,
            "UPDATE jobs SET state='pending', lease_token=NULL, worker=NULL, error=?2,"
            " failures=failures+?3, preemptions=preemptions+?4 WHERE id=?1");
  VABS_PREP(end_failed,
            "UPDATE jobs SET state='failed', lease_token=NULL, error=?2, finished_at=?5,"
            " failures=failures+?3, preemptions=preemptions+?4 WHERE id=?1");
  VABS_PREP(blocked, "UPDATE jobs SET state='failed', error=?2, finished_at=?3 WHERE id=?1");
  VABS_PREP(imported,
            "UPDATE jobs SET state='done', finished_at=?2, wall_s=?3, error=NULL, "
            "worker='artifact-store' WHERE id=?1");
  VABS_PREP(worker,
            "INSERT INTO workers(id, hostname, threads, first_seen, last_seen, state, jobs_done)"
            " VALUES (?1, ?2, ?3, ?4, ?4, ?5, ?6) ON CONFLICT(id) DO UPDATE SET"
            " last_seen=excluded.last_seen, state=excluded.state,"
            " jobs_done=max(workers.jobs_done, excluded.jobs_done)");
  VABS_PREP(event,
            "INSERT INTO protocol_events(kind, count) VALUES (?1, ?2) ON CONFLICT(kind) DO UPDATE"
            " SET count=count+excluded.count");
  VABS_PREP(spec, "SELECT spec FROM jobs WHERE id=?1");
  // Result rows take their grid position (variant, seed, density, ...) from the job's labels.
  VABS_PREP(episode,
            "INSERT OR REPLACE INTO episodes(job_key, variant, training_seed, town, weather_split,"
            " weather, density, repetition, route, outcome, steps, distance_m, route_length_m,"
            " red_lights, seed, state_hash, hit_while_stopped) SELECT key, variant,"
            " coalesce(training_seed, 0), town, weather_split, ?2, density, repetition, ?3, ?4, ?5,"
            " ?6, ?7, ?8, ?9, ?10, ?11 FROM jobs WHERE id=?1");
  VABS_PREP(curve,
            "INSERT OR REPLACE INTO training_curves(job_key, variant, training_seed, step, loss,"
            " val_loss, learning_rate) SELECT key, variant, coalesce(training_seed, 0), ?2, ?3,"
            " ?4, ?5 FROM jobs WHERE id=?1");
  VABS_PREP(
      perception,
      "INSERT OR REPLACE INTO perception_metrics(job_key, variant, training_seed, name, value)"
      " SELECT key, variant, coalesce(training_seed, 0), ?2, ?3 FROM jobs WHERE id=?1");
  VABS_PREP(progress,
            "INSERT OR REPLACE INTO job_progress(job_id, job_key, attempt, worker, step,"
            " total_steps, loss, samples_per_s, eta_s, updated_at)"
            " VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)");
  VABS_PREP(savepoint, "SAVEPOINT result_rows");
  VABS_PREP(release, "RELEASE result_rows");
  VABS_PREP(rollback_to, "ROLLBACK TO result_rows");
#undef VABS_PREP
  store->st_ = std::move(st);
  store->Tick();
  return store;
}

StateStore::~StateStore() {
  if (in_transaction_) (void)db_->Rollback();
  st_.reset();
  db_.reset();
  if (lock_fd_ >= 0) ::close(lock_fd_);  // releases the flock
}

void StateStore::Tick() { now_ = NowIso(); }

Result<int64_t> StateStore::RegisterStudy(const std::string& name, uint64_t seed,
                                          const std::string& spec_text,
                                          const std::vector<proto::JobSpec>& jobs) {
  const std::string sha = Sha256Hex(spec_text);
  {
    VABS_ASSIGN_OR_RETURN(Statement q,
                          db_->Prepare("SELECT id, spec_sha256 FROM studies WHERE name=?1"));
    q.Bind(1, name);
    VABS_ASSIGN_OR_RETURN(bool row, q.Step());
    if (row) {
      if (q.ColumnText(1) != sha) {
        return Status::FailedPrecondition(
            db_->path() + ": study \"" + name +
            "\" was planned here from a different spec; resume it with its original spec, or "
            "give the changed study a new name or a new --db");
      }
      return q.ColumnInt(0);
    }
  }
  {
    // A file holds one study: the views group by variant, so a second study's rows would
    // merge into the first's tables ("2/2 seeds" of two different models averaged).
    VABS_ASSIGN_OR_RETURN(
        Statement q, db_->Prepare("SELECT name, spec_sha256 FROM studies ORDER BY id LIMIT 1"));
    VABS_ASSIGN_OR_RETURN(bool row, q.Step());
    if (row) {
      const std::filesystem::path db_path(db_->path());
      const std::string suggestion = (db_path.parent_path() / (name + ".db")).string();
      return Status::FailedPrecondition(
          db_->path() + " holds study \"" + q.ColumnText(0) + "\" (spec sha256 " +
          q.ColumnText(1).substr(0, 12) + "); it cannot also hold study \"" + name +
          "\" (spec sha256 " + sha.substr(0, 12) +
          "): a study file holds one study, so that no table mixes two. Run \"" + name +
          "\" with a new --db, e.g. --db " + suggestion +
          " (the --store can be shared: common jobs are reused)");
    }
  }
  VABS_RETURN_IF_ERROR(Begin());
  VABS_ASSIGN_OR_RETURN(Statement study,
                        db_->Prepare("INSERT INTO studies(name, seed, spec_text, spec_sha256, "
                                     "created_at) VALUES (?1, ?2, ?3, ?4, ?5)"));
  VABS_RETURN_IF_ERROR(
      study.Bind(1, name).Bind(2, seed).Bind(3, spec_text).Bind(4, sha).Bind(5, now_).Run());
  const int64_t id = db_->LastInsertRowId();
  if (Status s = InsertJobs(id, jobs); !s.ok()) {
    (void)db_->Rollback();
    in_transaction_ = false;
    return s.WithContext("registering the jobs of study " + name);
  }
  // Table I of the report: the annotation cost of each variant, from the spec itself.
  proto::StudySpec parsed;
  if (ParseTextProto(spec_text, name, &parsed).ok()) {
    Status s = results::RecordAnnotationCosts(*db_, id, parsed);
    if (!s.ok()) {
      (void)db_->Rollback();
      in_transaction_ = false;
      return s.WithContext("recording the annotation cost of study " + name);
    }
  }
  VABS_RETURN_IF_ERROR(Commit());
  return id;
}

Status StateStore::InsertJobs(int64_t id, const std::vector<proto::JobSpec>& jobs) {
  VABS_ASSIGN_OR_RETURN(
      Statement job,
      db_->Prepare("INSERT OR IGNORE INTO jobs(key, kind, kind_version, seed, spec, created_at,"
                   " stage, variant, training_seed, density, repetition, town, weather_split)"
                   " VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13)"));
  VABS_ASSIGN_OR_RETURN(
      Statement member,
      db_->Prepare("INSERT OR IGNORE INTO study_jobs(study_id, job_key) VALUES (?1, ?2)"));
  VABS_ASSIGN_OR_RETURN(
      Statement edge,
      db_->Prepare("INSERT OR IGNORE INTO job_inputs(job_key, input_key) VALUES (?1, ?2)"));
  for (const auto& spec : jobs) {
    const auto& l = spec.labels();
    job.Bind(1, spec.key())
        .Bind(2, GetJobKind(spec.kind()).name)
        .Bind(3, static_cast<int64_t>(spec.kind_version()))
        .Bind(4, spec.seed())
        .BindBlob(5, spec.SerializeAsString())
        .Bind(6, now_)
        .Bind(7, l.stage())
        .Bind(8, l.variant());
    if (l.has_training_seed())
      job.Bind(9, l.training_seed());
    else
      job.BindNull(9);
    std::string density = proto::Density_Name(l.density());
    for (auto& c : density) c = static_cast<char>(std::tolower(c));
    if (l.density() == proto::DENSITY_UNSPECIFIED) density.clear();
    job.Bind(10, density).Bind(11, l.repetition()).Bind(12, l.town()).Bind(13, l.weather_split());
    Status s = job.Run();
    if (s.ok()) s = member.Bind(1, id).Bind(2, spec.key()).Run();
    for (const auto& input : spec.input_keys()) {
      if (s.ok()) s = edge.Bind(1, spec.key()).Bind(2, input).Run();
    }
    VABS_RETURN_IF_ERROR(s);
  }
  return Status::Ok();
}

Result<std::vector<StoredJob>> StateStore::AddJobs(int64_t study_id,
                                                   const std::vector<proto::JobSpec>& jobs) {
  VABS_RETURN_IF_ERROR(Begin());
  VABS_RETURN_IF_ERROR(InsertJobs(study_id, jobs));
  VABS_ASSIGN_OR_RETURN(
      Statement q,
      db_->Prepare("SELECT id, state, attempts, failures, preemptions FROM jobs WHERE key = ?1"));
  std::vector<StoredJob> out;
  for (const auto& spec : jobs) {
    q.Bind(1, spec.key());
    VABS_ASSIGN_OR_RETURN(bool row, q.Step());
    VABS_CHECK(row);  // just inserted (or already there)
    StoredJob j;
    j.id = q.ColumnInt(0);
    j.key = spec.key();
    const std::string state = q.ColumnText(1);
    // A key another study of this file finished stays done; anything else starts pending.
    j.state = state == "done" ? JobState::kDone : JobState::kPending;
    j.attempts = static_cast<int>(q.ColumnInt(2));
    j.failures = static_cast<int>(q.ColumnInt(3));
    j.preemptions = static_cast<int>(q.ColumnInt(4));
    q.Reset();
    out.push_back(std::move(j));
  }
  return out;
}

Result<std::vector<StoredJob>> StateStore::LoadJobs(int64_t study_id) {
  VABS_ASSIGN_OR_RETURN(
      Statement q,
      db_->Prepare("SELECT j.id, j.key, j.state, j.attempts, j.failures, j.preemptions,"
                   " coalesce(j.lease_token, ''), coalesce(j.worker, ''),"
                   " coalesce(j.started_at, ''), coalesce(j.run_started_at, '')"
                   " FROM jobs j JOIN study_jobs s ON s.job_key = j.key"
                   " WHERE s.study_id = ?1"));
  q.Bind(1, study_id);
  std::vector<StoredJob> out;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, q.Step());
    if (!row) break;
    StoredJob j;
    j.id = q.ColumnInt(0);
    j.key = q.ColumnText(1);
    const std::string state = q.ColumnText(2);
    j.state = state == "running"  ? JobState::kRunning
              : state == "done"   ? JobState::kDone
              : state == "failed" ? JobState::kFailed
                                  : JobState::kPending;
    j.attempts = static_cast<int>(q.ColumnInt(3));
    j.failures = static_cast<int>(q.ColumnInt(4));
    j.preemptions = static_cast<int>(q.ColumnInt(5));
    j.lease_token = q.ColumnText(6);
    j.worker = q.ColumnText(7);
    j.started_at = q.ColumnText(8);
    j.run_started_at = q.ColumnText(9);
    out.push_back(std::move(j));
  }
  return out;
}

Result<std::string> StateStore::LoadSpecBytes(int64_t id) {
  Statement& q = st_->spec;
  q.Bind(1, id);
  auto row = q.Step();
  if (!row.ok()) {
    q.Reset();
    return row.status();
  }
  if (!*row) {
    q.Reset();
    return Status::NotFound("job #" + std::to_string(id) + " is not in " + db_->path());
  }
  std::string bytes = q.ColumnBlob(0);
  q.Reset();
  return bytes;
}

Status StateStore::Begin() {
  if (in_transaction_) return Status::Ok();
  VABS_RETURN_IF_ERROR(db_->Begin());
  in_transaction_ = true;
  return Status::Ok();
}

Status StateStore::Commit() {
  if (!in_transaction_) return Status::Ok();
  in_transaction_ = false;
  return db_->Commit();
}

Status StateStore::MarkStarted(int64_t id, int attempt, const std::string& at) {
  VABS_RETURN_IF_ERROR(Begin());
  return st_->started.Bind(1, id).Bind(2, attempt).Bind(3, at).Run();
}

Status StateStore::MarkRunning(int64_t id, int attempt, const std::string& worker,
                               const std::string& lease_token) {
  VABS_RETURN_IF_ERROR(Begin());
  return st_->running.Bind(1, id)
      .Bind(2, attempt)
      .Bind(3, worker)
      .Bind(4, lease_token)
      .Bind(5, now_)
      .Run();
}

template <typename F>
Status StateStore::AllOrNothing(F write) {
  VABS_RETURN_IF_ERROR(Begin());
  VABS_RETURN_IF_ERROR(st_->savepoint.Run());
  Status s = write();
  if (!s.ok()) {
    Status undo = st_->rollback_to.Run();
    if (undo.ok()) undo = st_->release.Run();
    VABS_RETURN_IF_ERROR(undo);
    return s;
  }
  return st_->release.Run();
}

Status StateStore::MarkDone(int64_t id, const std::string& key, const Attempt& attempt,
                            const proto::JobResult& result) {
  return AllOrNothing([&]() -> Status {
    VABS_RETURN_IF_ERROR(BindAttempt(st_->attempt, id, key, attempt, now_)
                             .Bind(7, "done")
                             .BindNull(8)
                             .Bind(11, result.wall_s())
                             .Run());
    VABS_RETURN_IF_ERROR(st_->done.Bind(1, id).Bind(2, attempt.worker).Bind(3, now_).Run());
    VABS_RETURN_IF_ERROR(st_->result.Bind(1, id)
                             .Bind(2, result.digest())
                             .Bind(3, result.applied_seed())
                             .Bind(4, result.code_version())
                             .Bind(5, attempt.number)
                             .Bind(6, attempt.worker)
                             .Bind(7, result.wall_s())
                             .BindBlob(8, result.SerializeAsString())
                             .Bind(9, key)
                             .Run());
    return WriteResultRows(id, key, result);
  });
}

Status StateStore::WriteResultRows(int64_t id, const std::string& key,
                                   const proto::JobResult& result) {
  for (const auto& m : result.metrics()) {
    VABS_RETURN_IF_ERROR(st_->metric.Bind(1, key).Bind(2, m.name()).Bind(3, m.value()).Run());
  }
  for (const auto& a : result.artifacts()) {
    VABS_RETURN_IF_ERROR(
        st_->artifact.Bind(1, key).Bind(2, a.path()).Bind(3, a.sha256()).Bind(4, a.size()).Run());
  }
  for (const auto& e : result.episodes()) {
    std::string outcome = proto::Outcome_Name(e.outcome());
    for (auto& c : outcome) c = static_cast<char>(std::tolower(c));
    VABS_RETURN_IF_ERROR(st_->episode.Bind(1, id)
                             .Bind(2, e.weather())
                             .Bind(3, e.route())
                             .Bind(4, outcome)
                             .Bind(5, e.steps())
                             .Bind(6, e.distance_m())
                             .Bind(7, e.route_length_m())
                             .Bind(8, e.red_lights())
                             .Bind(9, e.seed())
                             .Bind(10, e.state_hash())
                             .Bind(11, static_cast<int64_t>(e.hit_while_stopped()))
                             .Run()
                             .WithContext("episode row of job " + key));
  }
  for (const auto& p : result.curve()) {
    VABS_RETURN_IF_ERROR(st_->curve.Bind(1, id)
                             .Bind(2, p.step())
                             .Bind(3, p.loss())
                             .Bind(4, p.val_loss())
                             .Bind(5, p.learning_rate())
                             .Run());
  }
  for (const auto& m : result.perception()) {
    VABS_RETURN_IF_ERROR(st_->perception.Bind(1, id).Bind(2, m.name()).Bind(3, m.value()).Run());
  }
  return Status::Ok();
}

Status StateStore::EndAttempt(int64_t id, const std::string& key, const Attempt& attempt,
                              AttemptEnd end, const std::string& error, bool final) {
  VABS_RETURN_IF_ERROR(Begin());
  const int failure = end == AttemptEnd::kFailed || end == AttemptEnd::kLost ? 1 : 0;
  const int preempt = end == AttemptEnd::kPreempted ? 1 : 0;
  Statement& job = final ? st_->end_failed : st_->end_pending;
  job.Bind(1, id).Bind(2, error).Bind(3, failure).Bind(4, preempt);
  if (final) job.Bind(5, now_);
  VABS_RETURN_IF_ERROR(job.Run());
  const char* outcome = end == AttemptEnd::kFailed      ? "failed"
                        : end == AttemptEnd::kLost      ? "lost"
                        : end == AttemptEnd::kPreempted ? "preempted"
                                                        : "interrupted";
  return BindAttempt(st_->attempt, id, key, attempt, now_)
      .Bind(7, outcome)
      .Bind(8, error)
      .BindNull(11)
      .Run();
}

Status StateStore::MarkBlocked(int64_t id, const std::string& error) {
  VABS_RETURN_IF_ERROR(Begin());
  return st_->blocked.Bind(1, id).Bind(2, error).Bind(3, now_).Run();
}

Status StateStore::ImportDone(int64_t id, const std::string& key, const proto::JobResult& result,
                              const Attempt* attempt) {
  // The attempt that ran it is known (the file says it was running): it is recorded as the
  // one that finished, as if its RESULT had arrived.
  if (attempt != nullptr) return MarkDone(id, key, *attempt, result);
  return AllOrNothing([&]() -> Status {
    VABS_RETURN_IF_ERROR(st_->imported.Bind(1, id).Bind(2, now_).Bind(3, result.wall_s()).Run());
    VABS_RETURN_IF_ERROR(st_->result.Bind(1, id)
                             .Bind(2, result.digest())
                             .Bind(3, result.applied_seed())
                             .Bind(4, result.code_version())
                             .Bind(5, 0)
                             .Bind(6, "artifact-store")
                             .Bind(7, result.wall_s())
                             .BindBlob(8, result.SerializeAsString())
                             .Bind(9, key)
                             .Run());
    return WriteResultRows(id, key, result);
  });
}

Status StateStore::UpsertWorker(const std::string& id, const std::string& hostname, int threads,
                                const std::string& state, int64_t jobs_done) {
  if (id.empty()) return Status::Ok();
  VABS_RETURN_IF_ERROR(Begin());
  return st_->worker.Bind(1, id)
      .Bind(2, hostname)
      .Bind(3, threads)
      .Bind(4, now_)
      .Bind(5, state)
      .Bind(6, jobs_done)
      .Run();
}

Status StateStore::AddProtocolEvents(const std::map<std::string, int64_t>& counts) {
  if (counts.empty()) return Status::Ok();
  VABS_RETURN_IF_ERROR(Begin());
  for (const auto& [kind, n] : counts) {
    VABS_RETURN_IF_ERROR(st_->event.Bind(1, kind).Bind(2, n).Run());
  }
  return Status::Ok();
}

Status StateStore::WriteProgress(int64_t id, const std::string& key, const ProgressRow& p) {
  VABS_RETURN_IF_ERROR(Begin());
  return st_->progress.Bind(1, id)
      .Bind(2, key)
      .Bind(3, p.attempt)
      .Bind(4, p.worker)
      .Bind(5, p.step)
      .Bind(6, p.total_steps)
      .Bind(7, p.loss)
      .Bind(8, p.samples_per_s)
      .Bind(9, p.eta_s)
      .Bind(10, p.updated_at)
      .Run();
}

Status StateStore::FinishStudy(int64_t study_id) {
  VABS_RETURN_IF_ERROR(Begin());
  VABS_ASSIGN_OR_RETURN(
      Statement q,
      db_->Prepare("UPDATE studies SET finished_at=?2 WHERE id=?1 AND finished_at IS NULL"));
  return q.Bind(1, study_id).Bind(2, now_).Run();
}

Result<RetrySummary> StateStore::RetryFailed(
    const std::string& stage, const std::string& key_prefix,
    const std::function<bool(const std::string&)>& output_exists) {
  // The chosen failed jobs and, through job_inputs, the failed jobs downstream of them.
  static constexpr char kChosen[] =
      "WITH RECURSIVE chosen(key) AS ("
      " SELECT key FROM jobs WHERE state='failed' AND (?1='' OR stage=?1)"
      "  AND substr(key, 1, length(?2))=?2"
      " UNION"
      " SELECT ji.job_key FROM job_inputs ji JOIN chosen c ON ji.input_key=c.key"
      "  JOIN jobs j ON j.key=ji.job_key WHERE j.state='failed')";
  RetrySummary summary;
  VABS_RETURN_IF_ERROR(Begin());
  {
    VABS_ASSIGN_OR_RETURN(Statement q,
                          db_->Prepare(std::string(kChosen) +
                                       " SELECT key, coalesce(error, '') LIKE 'blocked:%' FROM jobs"
                                       " WHERE key IN chosen ORDER BY id"));
    q.Bind(1, stage).Bind(2, key_prefix);
    while (true) {
      VABS_ASSIGN_OR_RETURN(const bool row, q.Step());
      if (!row) break;
      summary.keys.push_back(q.ColumnText(0));
      ++(q.ColumnInt(1) ? summary.blocked : summary.failed);
    }
  }
  if (summary.keys.empty()) {
    VABS_RETURN_IF_ERROR(Commit());
    const std::string of_stage = stage.empty() ? "" : " of stage \"" + stage + "\"";
    const std::string with_key =
        key_prefix.empty() ? "" : " with a key starting \"" + key_prefix + "\"";
    return Status::NotFound("no failed job" + of_stage + with_key +
                            " in the file; `vabs status DB` lists the failed jobs");
  }
  {
    VABS_ASSIGN_OR_RETURN(Statement u,
                          db_->Prepare(std::string(kChosen) +
                                       " UPDATE jobs SET state='pending', failures=0, error=NULL,"
                                       " lease_token=NULL, worker=NULL, finished_at=NULL"
                                       " WHERE key IN chosen"));
    VABS_RETURN_IF_ERROR(u.Bind(1, stage).Bind(2, key_prefix).Run());
  }
  // Upstream: done inputs whose output is gone, and theirs in turn.
  {
    VABS_ASSIGN_OR_RETURN(Statement inputs,
                          db_->Prepare("SELECT ji.input_key FROM job_inputs ji JOIN jobs j ON"
                                       " j.key=ji.input_key WHERE ji.job_key=?1 AND"
                                       " j.state='done'"));
    VABS_ASSIGN_OR_RETURN(Statement rerun,
                          db_->Prepare("UPDATE jobs SET state='pending', lease_token=NULL,"
                                       " worker=NULL, finished_at=NULL, error='its output was"
                                       " missing from the store at vabs retry' WHERE key=?1"));
    std::vector<std::string> todo = summary.keys;
    while (!todo.empty()) {
      const std::string key = todo.back();
      todo.pop_back();
      inputs.Reset();
      inputs.Bind(1, key);
      std::vector<std::string> gone;
      while (true) {
        VABS_ASSIGN_OR_RETURN(const bool row, inputs.Step());
        if (!row) break;
        if (!output_exists(inputs.ColumnText(0))) gone.push_back(inputs.ColumnText(0));
      }
      for (const auto& g : gone) {
        rerun.Reset();
        VABS_RETURN_IF_ERROR(rerun.Bind(1, g).Run());
        summary.keys.push_back(g);
        ++summary.missing;
        todo.push_back(g);
      }
    }
  }
  VABS_RETURN_IF_ERROR(db_->Exec("UPDATE studies SET finished_at=NULL"));
  VABS_RETURN_IF_ERROR(Commit());
  return summary;
}

}  // namespace vabs::results
