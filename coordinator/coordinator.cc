// The coordinator's loop: one poll with a timeout equal to the shortest timer; every state
// change of an iteration is committed in one transaction before that iteration's replies go
// out ("a state change is committed before it is sent").
#include "coordinator/coordinator.h"

#include <sys/resource.h>

#include <algorithm>
#include <cmath>
#include <deque>
#include <mutex>
#include <random>
#include <unordered_map>
#include <unordered_set>
#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "coordinator/adaptive_seeds.h"
#include "coordinator/cost_model.h"
#include "coordinator/curve_auth.h"
#include "coordinator/scheduler.h"
#include "coordinator/state_store.h"
#include "shared/artifact_store.h"
#include "shared/job_kinds.h"
#include "shared/log.h"
#include "shared/wire.h"

namespace vabs::coordinator {
namespace {

using Clock = std::chrono::steady_clock;
using Millis = std::chrono::milliseconds;

// In memory per job: only what scheduling needs (the spec stays in the file until assigned).
struct Job {
  int64_t id = 0;  // jobs.id in the file
  std::string key;
  uint64_t seed = 0;
  proto::JobKind kind = proto::JOB_KIND_UNSPECIFIED;
  JobState state = JobState::kPending;
  uint8_t stage = 0;
  int attempts = 0;
  int failures = 0;
  int waiting_inputs = 0;
  double cost_s = 0.0;  // static estimate (cost_model.h), before calibration by its stage
  std::vector<uint32_t> inputs;
  std::vector<uint32_t> dependents;
  std::string lease;  // token while running
};

struct Lease {
  uint32_t job = 0;
  std::string identity;  // ROUTER identity of the holder; empty after a restart until claimed
  Attempt attempt;
  Clock::time_point deadline;
  // When it became its worker's running job (the front of its list); max while queued.
  Clock::time_point run_started = Clock::time_point::max();
  bool restored = false;  // from the file after a restart, not yet claimed by its worker
  bool revoking = false;  // asked back (queued, not started) for an idle worker
  // For the running list: the job's grid labels (from its spec) and its latest progress.
  std::string variant;
  int64_t training_seed = -1;  // -1: none
  bool has_progress = false;
  ProgressRow progress;
  Clock::time_point progress_at;
};

void SetLabels(const proto::JobLabels& labels, Lease* lease) {
  lease->variant = labels.variant();
  lease->training_seed =
      labels.has_training_seed() ? static_cast<int64_t>(labels.training_seed()) : -1;
}

// Why a PROGRESS cannot be right ("" if it can): the field and its value.
std::string BadProgressField(const proto::Progress& p) {
  auto real = [](const char* name, double v, bool non_negative) -> std::string {
    if (std::isnan(v)) return std::string(name) + " is NaN";
    if (!std::isfinite(v)) return std::string(name) + " is infinite";
    if (non_negative && v < 0)
      return std::string(name) + " is negative (" + std::to_string(v) + ")";
    return "";
  };
  if (p.step() < 0) return "step is negative (" + std::to_string(p.step()) + ")";
  if (p.total_steps() < 0)
    return "total_steps is negative (" + std::to_string(p.total_steps()) + ")";
  if (p.step() > p.total_steps()) {
    return "step " + std::to_string(p.step()) + " is past total_steps " +
           std::to_string(p.total_steps());
  }
  for (std::string bad : {real("loss", p.loss(), false), real("eta_s", p.eta_s(), true),
                          real("samples_per_s", p.samples_per_s(), true)}) {
    if (!bad.empty()) return bad;
  }
  return "";
}

// A worker runs one job at a time (worker/worker.h); its `threads` are the threads of that job.
constexpr int kJobsPerWorker = 1;

struct Worker {
  std::string id;  // from READY (or a heartbeat), for the file and the logs
  std::string hostname;
  int threads = 1;
  bool registered = false;          // sent READY to this coordinator
  int capacity = 1;                 // leases it may hold: kJobsPerWorker + the prefetch
  std::vector<std::string> leases;  // running first, then queued on the worker
  Clock::time_point last_seen;
  int64_t jobs_done = 0;
  bool in_idle_queue = false;       // listed in Impl::idle (at most once)
  bool in_prefetch_queue = false;   // listed in Impl::prefetch (at most once)
  // Rate limit of well-formed messages: a token bucket.
  double tokens = -1;  // < 0: full on first use
  Clock::time_point refilled;
};

// A peer that sends malformed frames: counted per identity (or per CURVE key, which survives
// reconnects), dropped at CoordinatorOptions::max_bad_frames.
struct BadPeer {
  int strikes = 0;
  Clock::time_point last_strike;
  Clock::time_point banned_until;  // epoch: not banned
};

// The socket options of the coordinator side, in one place; CURVE (if any) is set up on the
// socket before this, and bind after. A frame over kMaxFrameBytes makes libzmq drop the peer.
void ConfigureRouter(zmq::socket_t& router) {
  router.set(zmq::sockopt::maxmsgsize, kMaxFrameBytes);
  router.set(zmq::sockopt::linger, 1000);
  router.set(zmq::sockopt::sndhwm, 100000);
  router.set(zmq::sockopt::rcvhwm, 100000);
}

// The CURVE public key the ZAP handler put on a frame ("" without CURVE).
std::string PeerKey(zmq::message_t& frame) {
  try {
    const char* key = frame.gets("User-Id");
    return key == nullptr ? std::string() : std::string(key);
  } catch (const zmq::error_t&) {
    return std::string();  // no such property: not a CURVE connection
  }
}

}  // namespace

struct Coordinator::Impl {
  CoordinatorOptions options;
  StudyInput study;
  std::unique_ptr<StateStore> store;
  int64_t study_id = 0;

  std::vector<Job> jobs;
  std::vector<std::string> stage_names;
  ReadyQueue ready;  // longest remaining path first (scheduler.h)
  // Per stage: measured and estimated seconds of its finished jobs, to calibrate estimates.
  struct StageCost {
    double measured_s = 0, estimated_s = 0;
    int64_t n = 0;
  };
  std::vector<StageCost> stage_cost;
  std::unique_ptr<AdaptiveSeeds> adaptive;  // with seeds { ... } in the spec
  std::unordered_map<std::string, Lease> leases;
  std::unordered_map<std::string, Worker> workers;
  std::unordered_map<std::string, std::string> identity_of;  // worker id -> ROUTER identity
  // Workers that hold nothing, in the order they became idle, and workers with a free queue
  // slot, round robin. Each worker is listed at most once in each (flags on Worker), so both
  // stay bounded by the number of workers; entries may be stale and are checked when taken.
  std::deque<std::string> idle;
  std::deque<std::string> prefetch;
  // Restored leases not yet claimed, per worker id (so a READY or heartbeat can free them).
  std::unordered_map<std::string, int> restored_of;
  // Lease tokens of the latest accepted results: a re-sent result is acknowledged quietly.
  std::deque<std::string> recent_tokens;
  std::unordered_map<std::string, bool> recent_set;
  StateCounts counts;
  std::vector<StateCounts> stage_counts;
  int64_t imported = 0;
  bool loading = true;
  bool stopping = false;
  Clock::time_point stop_deadline;
  int64_t iterations = 0, commits = 0;
  double drain_s = 0, commit_s = 0, send_s = 0;
  std::map<std::string, int64_t> events_pending, events_total;
  // Progress accepted since the last write to job_progress, by jobs.id (key, row).
  std::unordered_map<int64_t, std::pair<std::string, ProgressRow>> progress_pending;
  struct Start {
    int64_t id;
    int attempt;
    std::string at;
  };
  std::vector<Start> starts_pending;  // attempts that began to run, for jobs.run_started_at
  Clock::time_point next_progress_flush;

  zmq::context_t context{1};
  zmq::socket_t router;
  // After the socket (HandshakeMonitor's lifetime rule); before it, the context (ZapHandler's).
  std::unique_ptr<CurveServerAuth> curve;
  std::unordered_map<std::string, BadPeer> bad_peers;  // by CURVE key, else by identity
  int64_t peers_banned = 0;
  std::string endpoint;
  std::vector<std::pair<std::string, std::string>> outbox;  // identity, frame; after commit
  std::mt19937_64 token_rng{std::random_device{}()};

  Clock::time_point started = Clock::now();
  int64_t done_at_start = 0;  // jobs already done (earlier runs, the store) when Run began
  std::deque<std::pair<Clock::time_point, int64_t>> rate_samples;
  mutable std::mutex snapshot_mu;
  Snapshot last_snapshot;

  Millis expiry() const { return options.heartbeat_interval * options.liveness; }
  Millis resume_grace() const {
    return options.resume_grace.count() > 0 ? options.resume_grace
                                            : Millis(32000) + 2 * expiry();
  }
  double messages_per_s() const {
    if (options.max_messages_per_s > 0) return options.max_messages_per_s;
    return 20.0 + 4.0 * 1000.0 / std::max<int64_t>(1, options.heartbeat_interval.count());
  }
  int64_t max_job_s(const Job& job) const {
    return study.max_job_s > 0 ? study.max_job_s : DefaultMaxJobSeconds(job.kind);
  }

  // ---- setup -------------------------------------------------------------------------------

  Status Load() {
    VABS_ASSIGN_OR_RETURN(store, StateStore::Open(options.db_path));
    VABS_ASSIGN_OR_RETURN(
        study_id, store->RegisterStudy(study.name, study.seed, study.spec_text, study.jobs));
    if (study.spec.has_seeds()) {
      // Seeds added in an earlier run of this study come back into the DAG first.
      adaptive = std::make_unique<AdaptiveSeeds>(study.spec, study.jobs);
      VABS_ASSIGN_OR_RETURN(std::vector<proto::JobSpec> added,
                            adaptive->Resume(store->db(), study_id));
      VABS_RETURN_IF_ERROR(store->AddJobs(study_id, added).status());
      for (auto& job : added) study.jobs.push_back(std::move(job));
    }
    std::unordered_map<std::string, uint32_t> index;
    index.reserve(study.jobs.size());
    jobs.resize(study.jobs.size());
    std::map<std::string, uint8_t> stage_index;
    const std::vector<JobWork> work = WorkOfPlan(study.jobs);
    for (size_t i = 0; i < study.jobs.size(); ++i) {
      const auto& spec = study.jobs[i];
      Job& job = jobs[i];
      job.key = spec.key();
      job.seed = spec.seed();
      job.cost_s = EstimateSeconds(work[i]);
      if (adaptive) adaptive->Track(static_cast<uint32_t>(i), spec.labels(), false);
      job.kind = spec.kind();
      auto [it, added] = stage_index.emplace(spec.labels().stage(), stage_names.size());
      if (added) stage_names.push_back(spec.labels().stage());
      job.stage = it->second;
      index.emplace(job.key, static_cast<uint32_t>(i));
      for (const auto& input : spec.input_keys()) {
        auto in = index.find(input);
        VABS_CHECK(in != index.end());  // plans list inputs before dependents
        job.inputs.push_back(in->second);
        jobs[in->second].dependents.push_back(static_cast<uint32_t>(i));
      }
    }
    // The specs live in the file now; keep only the scheduling state in memory.
    study.jobs.clear();
    study.jobs.shrink_to_fit();
    stage_counts.resize(stage_names.size());
    stage_cost.resize(stage_names.size());

    VABS_ASSIGN_OR_RETURN(std::vector<StoredJob> rows, store->LoadJobs(study_id));
    const auto now = Clock::now();
    for (auto& row : rows) {
      auto it = index.find(row.key);
      if (it == index.end()) continue;
      Job& job = jobs[it->second];
      job.id = row.id;
      job.state = row.state;
      job.attempts = row.attempts;
      job.failures = row.failures;
      if (row.state == JobState::kRunning) {
        // A lease from before a restart: its worker may still deliver (it re-sends its result
        // and names its leases when it reconnects, which can take its longest backoff).
        job.lease = row.lease_token;
        Lease& lease = leases[row.lease_token];
        lease = Lease{it->second, "",
                      Attempt{row.attempts, row.worker, row.lease_token, row.started_at,
                              row.run_started_at},
                      now + resume_grace()};
        // One queued on its worker starts when its worker names it first (MarkRunning).
        if (!row.run_started_at.empty()) lease.run_started = now;
        lease.restored = true;
        ++restored_of[row.worker];
        proto::JobSpec spec;
        auto bytes = store->LoadSpecBytes(row.id);
        if (bytes.ok() && spec.ParseFromString(*bytes)) SetLabels(spec.labels(), &lease);
      }
    }
    VABS_RETURN_IF_ERROR(ImportFromArtifactStore());
    // Plan order is topological, so one pass settles readiness and blocked jobs.
    for (uint32_t i = 0; i < jobs.size(); ++i) {
      Job& job = jobs[i];
      job.waiting_inputs = 0;
      for (uint32_t in : job.inputs) {
        if (jobs[in].state != JobState::kDone) ++job.waiting_inputs;
        if (jobs[in].state == JobState::kFailed && job.state == JobState::kPending) {
          VABS_RETURN_IF_ERROR(Block(i, in));
        }
      }
      if (job.state == JobState::kPending && job.waiting_inputs == 0) ready.push_back(i);
    }
    for (const auto& job : jobs) Count(job, +1);
    if (adaptive) {
      for (uint32_t i = 0; i < jobs.size(); ++i) {
        if (jobs[i].state == JobState::kDone || jobs[i].state == JobState::kFailed) {
          adaptive->Ended(i);
        }
      }
    }
    UpdatePriorities();
    loading = false;
    VABS_RETURN_IF_ERROR(store->Commit());
    VABS_LOG(Info) << "study " << study.name << ": " << jobs.size() << " jobs, " << counts.done
                   << " done (" << imported << " from the artifact store), " << counts.failed
                   << " failed, " << leases.size() << " leases to resume (grace "
                   << resume_grace().count() << " ms)";
    return Status::Ok();
  }

  // Jobs whose verified result is in the artifact store are done without running, including
  // those the file says are running: a worker stored the result, and the coordinator died
  // before it committed the RESULT.
  Status ImportFromArtifactStore() {
    if (options.store_root.empty()) return Status::Ok();
    const ArtifactStore artifacts(options.store_root);
    for (auto& job : jobs) {
      if (job.state == JobState::kDone || job.state == JobState::kFailed) continue;
      auto result = artifacts.Load(job.key);
      if (result.status().code() == StatusCode::kNotFound) continue;
      if (result.ok() && result->applied_seed() != job.seed) {
        result =
            Status::Corruption(artifacts.KeyDir(job.key) + ": applied seed differs from the spec");
      }
      if (result.ok()) {
        Status valid = CheckJobResult(*result);
        if (!valid.ok()) result = valid.WithContext(artifacts.KeyDir(job.key));
      }
      // A job the file says is running was finished by that attempt's worker: its attempt is
      // the one recorded, not an import.
      const Attempt* ran = nullptr;
      if (job.state == JobState::kRunning) {
        auto lease = leases.find(job.lease);
        if (lease != leases.end()) ran = &lease->second.attempt;
      }
      Status s = result.ok() ? store->ImportDone(job.id, job.key, *result, ran) : result.status();
      if (!s.ok()) {
        VABS_LOG(Warning) << s.ToString() << "; the job runs again";
        continue;
      }
      if (job.state == JobState::kRunning) {
        auto lease = leases.find(job.lease);
        if (lease != leases.end()) {
          Unrestore(lease->second);
          leases.erase(lease);
        }
        job.lease.clear();
      }
      job.state = JobState::kDone;
      ++imported;
    }
    return Status::Ok();
  }

  Status Bind() {
    if (options.curve_secret_path.empty() != options.allow_list_path.empty()) {
      return Status::InvalidArgument(
          "CURVE needs both the coordinator's secret key and the allow-list of worker keys "
          "(--curve-secret FILE --allow-list FILE), or neither");
    }
    try {
      router = zmq::socket_t(context, zmq::socket_type::router);
      if (!options.curve_secret_path.empty()) {
        // Before bind: the ZAP handler must answer the first handshake.
        VABS_ASSIGN_OR_RETURN(curve, CurveServerAuth::Start(context, router,
                                                            options.curve_secret_path,
                                                            options.allow_list_path));
      }
      ConfigureRouter(router);
      router.bind(options.bind);
      endpoint = router.get(zmq::sockopt::last_endpoint);
    } catch (const zmq::error_t& e) {
      return Status::Unavailable("cannot bind the coordinator socket to " + options.bind + " (" +
                                 e.what() + "); pick another --bind address or port");
    }
    return Status::Ok();
  }

  // ---- the loop ----------------------------------------------------------------------------

  Status Run() {
    started = Clock::now();
    done_at_start = counts.done;
    auto next_heartbeat = started;
    auto next_expiry = started + options.heartbeat_interval / 2;
    auto next_tick = started;
    // Group commit: the first change opens a transaction, which is committed (and the replies
    // it covers sent) at most commit_window later, so one commit carries many jobs.
    auto commit_due = Clock::time_point::max();
    while (!Finished()) {
      if (options.stop != nullptr && options.stop->load()) {
        const auto now = Clock::now();
        if (!stopping) {
          stopping = true;
          stop_deadline = now + options.stop_drain;
          if (HeldLeases() > 0 && options.stop_drain.count() > 0) {
            VABS_LOG(Info) << "stopping: waiting up to " << options.stop_drain.count()
                           << " ms for the workers to hand back " << HeldLeases() << " jobs";
          }
        }
        if (HeldLeases() == 0 || now >= stop_deadline) {
          VABS_RETURN_IF_ERROR(StopHeldJobs());
          VABS_RETURN_IF_ERROR(FlushProgress(now, /*force=*/true));
          VABS_RETURN_IF_ERROR(store->Commit());
          SendOutbox();
          Publish(now);
          return Status::Cancelled("stopped with " +
                                   std::to_string(counts.pending + counts.running) +
                                   " jobs left; run the same command again to resume");
        }
      }
      if (options.reload != nullptr && options.reload->exchange(false)) ReloadAllowList();
      const auto now0 = Clock::now();
      const auto wake = std::min({next_heartbeat, next_expiry, next_tick, commit_due});
      const auto timeout =
          std::clamp(std::chrono::ceil<Millis>(wake - now0), Millis(0), Millis(100));
      zmq::pollitem_t items[] = {{router.handle(), 0, ZMQ_POLLIN, 0}};
      try {
        zmq::poll(items, 1, timeout);
      } catch (const zmq::error_t& e) {
        if (e.num() != EINTR) return Status::Internal(std::string("poll: ") + e.what());
      }
      store->Tick();
      ++iterations;
      const auto now = Clock::now();
      if (items[0].revents & ZMQ_POLLIN) VABS_RETURN_IF_ERROR(Drain(now));
      drain_s += std::chrono::duration<double>(Clock::now() - now).count();
      if (now >= next_expiry) {
        VABS_RETURN_IF_ERROR(ExpireLeases(now));
        next_expiry = now + options.heartbeat_interval / 2;
      }
      if (now >= next_heartbeat) {
        QueueHeartbeats();
        next_heartbeat = now + options.heartbeat_interval;
      }
      VABS_RETURN_IF_ERROR(GrowSeeds());
      if (!stopping) VABS_RETURN_IF_ERROR(AssignReadyJobs(now));
      VABS_RETURN_IF_ERROR(store->AddProtocolEvents(events_pending));
      events_pending.clear();
      VABS_RETURN_IF_ERROR(FlushProgress(now));
      if (store->InTransaction() && commit_due == Clock::time_point::max()) {
        commit_due = now + options.commit_window;
      }
      if (!store->InTransaction() || now >= commit_due || Finished()) {
        if (store->InTransaction()) ++commits;
        const auto c0 = Clock::now();
        VABS_RETURN_IF_ERROR(store->Commit());  // before anything it covers is sent
        const auto c1 = Clock::now();
        SendOutbox();
        commit_s += std::chrono::duration<double>(c1 - c0).count();
        send_s += std::chrono::duration<double>(Clock::now() - c1).count();
        commit_due = Clock::time_point::max();
      }
      if (now >= next_tick) {
        if (!stopping) RebalanceQueuedJobs();
        Publish(now);
        next_tick = now + options.tick_interval;
      }
    }
    VABS_RETURN_IF_ERROR(FinishStudy());
    Publish(Clock::now());
    Linger();
    return Status::Ok();
  }

  bool Finished() const { return counts.pending == 0 && counts.running == 0; }

  // Leases held by connected workers (what a stop waits for).
  size_t HeldLeases() const {
    size_t n = 0;
    for (const auto& [identity, w] : workers) n += w.leases.size();
    return n;
  }

  void ReloadAllowList() {
    if (!curve) {
      VABS_LOG(Warning) << "SIGHUP: no allow-list to reload (CURVE is off)";
      return;
    }
    Status s = curve->ReloadAllowList();
    if (!s.ok()) VABS_LOG(Warning) << "SIGHUP: " << s.ToString() << "; the old list stays";
  }

  Status Drain(Clock::time_point now) {
    for (int n = 0; n < 4096; ++n) {
      std::vector<zmq::message_t> frames;
      zmq::recv_result_t got;
      try {
        got = zmq::recv_multipart(router, std::back_inserter(frames), zmq::recv_flags::dontwait);
      } catch (const zmq::error_t& e) {
        CountEvent("receive_error", e.what());
        continue;
      }
      if (!got) break;
      if (frames.empty()) continue;
      const std::string identity = frames[0].to_string();
      const std::string key = PeerKey(frames.back());
      const std::string peer = key.empty() ? "id:" + identity : "key:" + key;
      if (Banned(peer, now)) {
        CountEvent("banned_peer_frame", "from " + peer);
        continue;
      }
      if (frames.size() != 2) {
        CountEvent("bad_framing", std::to_string(frames.size()) + " frames");
        VABS_RETURN_IF_ERROR(Strike(identity, peer, now));
        continue;
      }
      VABS_RETURN_IF_ERROR(HandleFrame(identity, peer, frames[1].to_string_view(), now));
    }
    return Status::Ok();
  }

  bool Banned(const std::string& peer, Clock::time_point now) {
    auto it = bad_peers.find(peer);
    if (it == bad_peers.end()) return false;
    if (now < it->second.banned_until) return true;
    if (it->second.strikes >= options.max_bad_frames) bad_peers.erase(it);  // served its time
    return false;
  }

  // One malformed frame from `peer`. At max_bad_frames the peer is dropped: told so (Reject),
  // its leases requeued as lost, its frames ignored for ban_duration.
  Status Strike(const std::string& identity, const std::string& peer, Clock::time_point now) {
    BadPeer& bad = bad_peers[peer];
    bad.last_strike = now;
    if (++bad.strikes < options.max_bad_frames) return Status::Ok();
    bad.banned_until = now + options.ban_duration;
    ++peers_banned;
    VABS_LOG(Warning) << "dropped peer " << peer << ": " << bad.strikes
                      << " malformed frames; ignoring it for " << options.ban_duration.count()
                      << " ms";
    proto::Envelope reply;
    reply.mutable_reject()->set_reason("too many malformed frames (" +
                                       std::to_string(bad.strikes) + "); dropped");
    Queue(identity, reply);
    auto w = workers.find(identity);
    if (w == workers.end()) return Status::Ok();
    VABS_RETURN_IF_ERROR(LoseWorkerLeases(w->second, "worker " + w->second.id + " was dropped"));
    VABS_RETURN_IF_ERROR(store->UpsertWorker(w->second.id, w->second.hostname, w->second.threads,
                                             "dropped", w->second.jobs_done));
    ForgetWorker(identity);
    return Status::Ok();
  }

  // A token bucket per peer for well-formed messages: a flood is refused like garbage.
  bool WithinRate(Worker& w, Clock::time_point now) {
    const double rate = messages_per_s(), burst = 2 * rate;
    if (w.tokens < 0) {
      w.tokens = burst;
    } else {
      w.tokens = std::min(burst,
                          w.tokens + rate * std::chrono::duration<double>(now - w.refilled).count());
    }
    w.refilled = now;
    if (w.tokens < 1) return false;
    w.tokens -= 1;
    return true;
  }

  Status HandleFrame(const std::string& identity, const std::string& peer, std::string_view payload,
                     Clock::time_point now) {
    auto decoded = DecodeEnvelope(payload);
    if (!decoded.ok()) {
      const std::string& m = decoded.status().message();
      const char* kind = m.find("magic") != std::string::npos              ? "bad_magic"
                         : m.find("no known message") != std::string::npos ? "unknown_message_type"
                                                                           : "truncated_or_garbage";
      CountEvent(kind, m);
      return Strike(identity, peer, now);
    }
    const proto::Envelope& env = *decoded;
    if (env.protocol_version() != kProtocolVersion) {
      CountEvent("wrong_protocol_version", "version " + std::to_string(env.protocol_version()));
      VABS_RETURN_IF_ERROR(Strike(identity, peer, now));
      proto::Envelope reply;
      reply.mutable_reject()->set_reason(
          "protocol version " + std::to_string(env.protocol_version()) +
          " is not this coordinator's (" + std::to_string(kProtocolVersion) +
          "); run a worker of the same vabs build");
      Queue(identity, reply);
      return Status::Ok();
    }
    if (Status bounds = CheckEnvelope(env); !bounds.ok()) {
      CountEvent("out_of_bounds", bounds.message());
      return Strike(identity, peer, now);
    }
    // RESULTs are not rate limited: they are bounded by the jobs handed out.
    if (!env.has_result() && !WithinRate(workers[identity], now)) {
      CountEvent("rate_limited", std::string(BodyName(env)) + " from " + peer);
      return Strike(identity, peer, now);
    }
    Worker& worker = Touch(identity, now);
    switch (env.body_case()) {
      case proto::Envelope::kReady:
        return OnReady(identity, worker, env.ready(), now);
      case proto::Envelope::kHeartbeat:
        return OnHeartbeat(identity, worker, env.heartbeat(), now);
      case proto::Envelope::kProgress:
        OnProgress(identity, worker, env.progress(), now);
        return Status::Ok();
      case proto::Envelope::kResult:
        return OnResult(identity, worker, env.result(), now);
      case proto::Envelope::kRelease:
        return OnRelease(identity, worker, env.release(), now);
      default:
        CountEvent("unexpected_message", BodyName(env));
        return Status::Ok();
    }
  }

  // Any message counts as a heartbeat of its sender and of the leases it holds.
  Worker& Touch(const std::string& identity, Clock::time_point now) {
    Worker& w = workers[identity];
    w.last_seen = now;
    for (const auto& token : w.leases) {
      auto it = leases.find(token);
      if (it != leases.end()) it->second.deadline = now + expiry();
    }
    return w;
  }

  Status OnReady(const std::string& identity, Worker& w, const proto::Ready& ready,
                 Clock::time_point now) {
    // READY while holding leases: the worker restarted and lost those jobs.
    VABS_RETURN_IF_ERROR(LoseWorkerLeases(w, "worker " + w.id + " restarted"));
    // The same worker id on another connection: that process is gone (it restarted).
    auto previous = identity_of.find(ready.worker_id());
    if (previous != identity_of.end() && previous->second != identity) {
      auto old = workers.find(previous->second);
      if (old != workers.end()) {
        VABS_RETURN_IF_ERROR(
            LoseWorkerLeases(old->second, "worker " + ready.worker_id() + " restarted"));
        ForgetWorker(previous->second);
      }
    }
    // Leases restored from before a coordinator restart that this worker no longer holds.
    VABS_RETURN_IF_ERROR(LoseRestoredLeasesOf(ready.worker_id(), {}));
    const bool fresh = !w.registered;
    w.registered = true;
    w.id = ready.worker_id();
    w.hostname = ready.hostname();
    w.threads = ready.threads();
    w.capacity = kJobsPerWorker + options.prefetch;
    identity_of[w.id] = identity;
    if (fresh) {
      VABS_LOG(Info) << "worker " << w.id << " ready (" << ready.code_version() << ")";
    }
    VABS_RETURN_IF_ERROR(store->UpsertWorker(w.id, w.hostname, w.threads, "idle", w.jobs_done));
    OfferSlots(identity, w);
    return Status::Ok();
  }

  // A heartbeat names every lease the worker holds (and the results it has not seen acked):
  // a lease it names that lives on another connection is re-bound to this one (the worker
  // reconnected, or this coordinator restarted); one this coordinator does not hold is
  // revoked, so the worker stops a doomed job; a restored lease of this worker it does not
  // name is gone.
  Status OnHeartbeat(const std::string& identity, Worker& w, const proto::Heartbeat& hb,
                     Clock::time_point now) {
    if (!hb.worker_id().empty() && w.id.empty()) w.id = hb.worker_id();
    std::vector<std::string> named(hb.lease_tokens().begin(), hb.lease_tokens().end());
    if (!hb.lease_token().empty() &&
        std::find(named.begin(), named.end(), hb.lease_token()) == named.end()) {
      named.insert(named.begin(), hb.lease_token());
    }
    proto::Envelope revoke;
    for (const auto& token : named) {
      if (std::find(w.leases.begin(), w.leases.end(), token) != w.leases.end()) continue;
      auto it = leases.find(token);
      if (it != leases.end() && !hb.worker_id().empty() && !it->second.attempt.worker.empty() &&
          hb.worker_id() != it->second.attempt.worker) {
        CountEvent("lease_of_another_worker",
                   hb.worker_id() + " names a lease of " + it->second.attempt.worker);
        it = leases.end();
      }
      if (it == leases.end()) {
        revoke.mutable_revoke()->add_lease_tokens(token);
        continue;
      }
      Lease& lease = it->second;
      if (!lease.identity.empty()) DropLease(lease.identity, token);
      Unrestore(lease);
      lease.identity = identity;
      lease.deadline = now + expiry();
      w.leases.push_back(token);
    }
    MarkRunning(w, now);
    if (!hb.worker_id().empty()) {
      VABS_RETURN_IF_ERROR(LoseRestoredLeasesOf(
          hb.worker_id(), std::unordered_set<std::string>(named.begin(), named.end())));
    }
    if (revoke.has_revoke()) {
      revoke.mutable_revoke()->set_reason(
          "this coordinator holds no such lease (it expired, timed out or went to another "
          "worker); drop the job");
      Queue(identity, revoke);
    }
    if (!w.registered && named.empty()) AskToRegister(identity);
    return Status::Ok();
  }

  // PROGRESS is kept (in memory now, in job_progress with the next batch) only from the
  // worker holding the lease and only with values that can be right. A refusal is counted and
  // logged, naming the worker and the field; the progress stored before it stays.
  void OnProgress(const std::string& identity, const Worker& w, const proto::Progress& p,
                  Clock::time_point now) {
    const std::string who = "worker " + (w.id.empty() ? std::string("(unregistered)") : w.id);
    auto it = leases.find(p.lease_token());
    if (it == leases.end()) {
      CountEvent("stale_progress",
                 who + " sent PROGRESS for lease " + p.lease_token() + ", which is not current");
      return;
    }
    Lease& lease = it->second;
    const Job& job = jobs[lease.job];
    if (lease.identity != identity) {
      CountEvent("progress_from_non_holder",
                 who + " sent PROGRESS for job " + job.key.substr(0, 12) + ", whose lease " +
                     p.lease_token() + " is held by " + lease.attempt.worker);
      return;
    }
    AcceptProgress(lease, p, who, now);
  }

  // Keeps `p` as the lease's latest progress if its values can be right, else counts the
  // refusal (naming `who` and the field) and keeps what was there.
  void AcceptProgress(Lease& lease, const proto::Progress& p, const std::string& who,
                      Clock::time_point now) {
    const Job& job = jobs[lease.job];
    if (const std::string bad = BadProgressField(p); !bad.empty()) {
      CountEvent("bad_progress",
                 who + ": PROGRESS of job " + job.key.substr(0, 12) + " refused: " + bad);
      return;
    }
    lease.has_progress = true;
    lease.progress_at = now;
    ProgressRow& row = lease.progress;
    row.attempt = lease.attempt.number;
    row.worker = lease.attempt.worker;
    row.step = p.step();
    row.total_steps = p.total_steps();
    row.loss = p.loss();
    row.samples_per_s = p.samples_per_s();
    row.eta_s = p.eta_s();
    row.updated_at = store->now();
    progress_pending[job.id] = {job.key, lease.progress};
  }

  // Writes the progress accepted since the last call: with a batch that is open anyway (no
  // commit of its own), else at most once per heartbeat interval, however many workers report.
  Status FlushProgress(Clock::time_point now, bool force = false) {
    for (const auto& start : starts_pending) {  // with the batch, like the lease they start
      VABS_RETURN_IF_ERROR(store->MarkStarted(start.id, start.attempt, start.at));
    }
    starts_pending.clear();
    if (progress_pending.empty()) return Status::Ok();
    if (!force && !store->InTransaction() && now < next_progress_flush) return Status::Ok();
    for (const auto& [id, row] : progress_pending) {
      VABS_RETURN_IF_ERROR(store->WriteProgress(id, row.first, row.second));
    }
    progress_pending.clear();
    next_progress_flush = now + options.heartbeat_interval;
    return Status::Ok();
  }

  Status OnResult(const std::string& identity, Worker& w, const proto::Result& msg,
                  Clock::time_point now) {
    const std::string& token = msg.lease_token();
    proto::Envelope ack;
    ack.mutable_ack()->set_lease_token(token);
    auto it = leases.find(token);
    if (it == leases.end()) {
      // A re-sent result that was committed already, or one whose lease is gone: either way
      // the worker may forget it.
      if (recent_set.count(token) == 0) {
        CountEvent("stale_result", "lease " + token + " is not current");
      }
      Queue(identity, ack);
      if (!w.registered) AskToRegister(identity);
      return Status::Ok();
    }
    const bool holder = it->second.identity == identity ||
                        (!msg.worker_id().empty() && msg.worker_id() == it->second.attempt.worker);
    if (!holder) {
      CountEvent("result_from_non_holder",
                 "lease " + token + " is held by " + it->second.attempt.worker + ", not " +
                     (msg.worker_id().empty() ? w.id : msg.worker_id()));
      return Status::Ok();
    }
    // Where the job ended, if no heartbeat carried it; written with the result's batch.
    if (msg.has_progress()) AcceptProgress(it->second, msg.progress(), "worker " + w.id, now);
    const Lease lease = it->second;
    Unrestore(it->second);
    leases.erase(it);
    DropLease(lease.identity, token);
    Job& job = jobs[lease.job];
    const proto::JobResult& r = msg.result();
    std::string rejected;
    if (r.key() != job.key) {
      rejected = "result names key " + r.key().substr(0, 12);
    } else if (r.applied_seed() != job.seed) {
      rejected = "applied seed " + std::to_string(r.applied_seed()) + " is not the job's " +
                 std::to_string(job.seed);
    } else if (Status valid = r.ok() ? CheckJobResult(r) : Status::Ok(); !valid.ok()) {
      rejected = valid.message();  // only a success writes rows; a failure keeps its error
    }
    if (!rejected.empty()) {
      // A result that cannot be recorded is the job's outcome, never the coordinator's end:
      // the same job would produce it again.
      CountEvent("rejected_result", job.key.substr(0, 12) + ": " + rejected);
      VABS_RETURN_IF_ERROR(FailAttempt(lease.job, lease.attempt, AttemptEnd::kFailed,
                                       "result rejected: " + rejected, true));
    } else if (r.ok()) {
      Status stored = Complete(lease.job, lease.attempt, w, r);
      if (!stored.ok()) {
        CountEvent("rejected_result", job.key.substr(0, 12) + ": " + stored.message());
        VABS_RETURN_IF_ERROR(FailAttempt(lease.job, lease.attempt, AttemptEnd::kFailed,
                                         "result rejected: " + stored.message(), true));
      }
    } else {
      VABS_RETURN_IF_ERROR(FailAttempt(lease.job, lease.attempt, AttemptEnd::kFailed,
                                       r.error().substr(0, kMaxTextBytes),
                                       r.failure() == proto::DETERMINISTIC));
    }
    RememberToken(token);
    Queue(identity, ack);
    // The result frees the worker: it is ready for the next job without another READY.
    if (w.registered)
      OfferSlots(identity, w);
    else
      AskToRegister(identity);
    return Status::Ok();
  }

  // A RELEASE gives one job back. With `leaving` the worker exits (SIGTERM, shutdown):
  // whatever else it holds goes back too, as preemptions. Without, it stays: the job was asked
  // back for an idle worker (not counted) or stopped on its own (a preemption).
  Status OnRelease(const std::string& identity, Worker& w, const proto::Release& msg,
                   Clock::time_point now) {
    const std::string why = "preempted: " + (msg.reason().empty() ? "released" : msg.reason());
    auto it = leases.find(msg.lease_token());
    if (it != leases.end() && (it->second.identity == identity || it->second.identity.empty())) {
      const Lease lease = it->second;
      Unrestore(it->second);
      leases.erase(it);
      DropLease(lease.identity, msg.lease_token());
      const bool moved = lease.revoking && !msg.leaving();
      VABS_LOG(Info) << "job " << jobs[lease.job].key.substr(0, 12) << " released by " << w.id
                     << " (" << msg.reason() << "); requeued, not counted as a failure";
      VABS_RETURN_IF_ERROR(FailAttempt(
          lease.job, lease.attempt, moved ? AttemptEnd::kInterrupted : AttemptEnd::kPreempted,
          moved ? "moved to an idle worker before it started" : why, false));
    }
    if (!msg.leaving()) {
      if (w.registered) OfferSlots(identity, w);
      return Status::Ok();
    }
    // A worker that leaves on a fresh connection (SIGTERM between reconnects) leaves the
    // connection it registered on too.
    std::vector<std::string> connections = {identity};
    if (auto first = identity_of.find(w.id);
        !w.id.empty() && first != identity_of.end() && first->second != identity) {
      connections.push_back(first->second);
    }
    bool registered = false;
    for (const auto& connection : connections) {
      auto held = workers.find(connection);
      if (held == workers.end()) continue;
      registered = registered || held->second.registered;
      for (const auto& token : std::vector<std::string>(held->second.leases)) {
        auto other = leases.find(token);
        if (other == leases.end()) continue;
        const Lease lease = other->second;
        leases.erase(other);
        DropLease(connection, token);
        VABS_RETURN_IF_ERROR(
            FailAttempt(lease.job, lease.attempt, AttemptEnd::kPreempted, why, false));
      }
    }
    if (registered) {
      VABS_RETURN_IF_ERROR(store->UpsertWorker(w.id, w.hostname, w.threads, "gone", w.jobs_done));
    }
    for (const auto& connection : connections) ForgetWorker(connection);  // it is leaving
    return Status::Ok();
  }

  // Removes a lease from its holder's list; the next one is then its running job.
  void DropLease(const std::string& identity, const std::string& token) {
    auto w = workers.find(identity);
    if (w == workers.end()) return;
    auto& held = w->second.leases;
    held.erase(std::remove(held.begin(), held.end(), token), held.end());
    MarkRunning(w->second, Clock::now());
  }

  // The worker runs its leases in order: the front one is running from now, if not before.
  void MarkRunning(Worker& w, Clock::time_point now) {
    if (w.leases.empty()) return;
    auto it = leases.find(w.leases.front());
    if (it != leases.end() && it->second.run_started == Clock::time_point::max()) {
      it->second.run_started = now;
      it->second.attempt.run_started_at = store->now();
      starts_pending.push_back({jobs[it->second.job].id, it->second.attempt.number,
                                store->now()});
    }
  }

  // A restored lease is claimed (or ends): it no longer waits for its worker.
  void Unrestore(Lease& lease) {
    if (!lease.restored) return;
    lease.restored = false;
    auto it = restored_of.find(lease.attempt.worker);
    if (it != restored_of.end() && --it->second <= 0) restored_of.erase(it);
  }

  // Ends the restored leases of worker `id` that it does not hold (not in `held`): not a
  // failure, the coordinator's restart cost them.
  Status LoseRestoredLeasesOf(const std::string& id,
                              const std::unordered_set<std::string>& held) {
    if (id.empty() || restored_of.count(id) == 0) return Status::Ok();
    std::vector<std::string> gone;
    for (const auto& [token, lease] : leases) {
      if (lease.restored && lease.attempt.worker == id && held.count(token) == 0) {
        gone.push_back(token);
      }
    }
    for (const auto& token : gone) {
      VABS_RETURN_IF_ERROR(LoseLease(token,
                                     "worker " + id + " no longer holds it after the coordinator "
                                     "restarted",
                                     AttemptEnd::kInterrupted));
    }
    return Status::Ok();
  }

  // Every lease of a worker that is gone: the running one is lost (a failure), the queued
  // ones never started (not counted).
  Status LoseWorkerLeases(Worker& w, const std::string& why) {
    const std::vector<std::string> held = w.leases;
    for (size_t i = 0; i < held.size(); ++i) {
      VABS_RETURN_IF_ERROR(
          LoseLease(held[i], why, i == 0 ? AttemptEnd::kLost : AttemptEnd::kInterrupted));
    }
    w.leases.clear();
    return Status::Ok();
  }

  void ForgetWorker(const std::string& identity) {
    auto w = workers.find(identity);
    if (w == workers.end()) return;
    auto id = identity_of.find(w->second.id);
    if (id != identity_of.end() && id->second == identity) identity_of.erase(id);
    workers.erase(w);
  }

  void AskToRegister(const std::string& identity) {
    proto::Envelope reply;
    reply.mutable_idle()->set_retry_ms(0);  // "send READY"
    Queue(identity, reply);
  }

  void RememberToken(const std::string& token) {
    constexpr size_t kRemembered = 4096;
    if (recent_set.emplace(token, true).second) recent_tokens.push_back(token);
    while (recent_tokens.size() > kRemembered) {
      recent_set.erase(recent_tokens.front());
      recent_tokens.pop_front();
    }
  }

  // ---- job state changes (each recorded in the batch transaction) --------------------------

  Status Complete(uint32_t i, const Attempt& attempt, Worker& w, const proto::JobResult& r) {
    Job& job = jobs[i];
    VABS_RETURN_IF_ERROR(store->MarkDone(job.id, job.key, attempt, r));
    for (const auto& m : r.metrics()) {
      if (m.name() == "resumed_from" && m.value() > 0) {
        VABS_LOG(Info) << "job " << job.key.substr(0, 12) << " (attempt " << attempt.number
                       << " on " << attempt.worker << ") resumed from its checkpoint at step "
                       << static_cast<int64_t>(m.value());
      }
    }
    SetState(i, JobState::kDone);
    job.lease.clear();
    ++w.jobs_done;
    // Calibrate the stage's estimates by what its jobs took; re-rank at 1, 2, 4, 8, ... jobs.
    StageCost& c = stage_cost[job.stage];
    c.measured_s += r.wall_s();
    c.estimated_s += job.cost_s;
    ++c.n;
    if ((c.n & (c.n - 1)) == 0) UpdatePriorities();
    for (uint32_t d : job.dependents) {
      if (--jobs[d].waiting_inputs == 0 && jobs[d].state == JobState::kPending) ready.push_back(d);
    }
    return Status::Ok();
  }

  // Ends an unsuccessful attempt: requeued (front of the queue) or, once the job has failed
  // max_attempts times or failed deterministically, failed along with its dependents.
  Status FailAttempt(uint32_t i, const Attempt& attempt, AttemptEnd end, const std::string& error,
                     bool deterministic) {
    Job& job = jobs[i];
    job.lease.clear();
    const bool counted = end == AttemptEnd::kFailed || end == AttemptEnd::kLost;
    if (counted) ++job.failures;
    const bool final = deterministic || job.failures >= study.max_attempts;
    const std::string message =
        final && !deterministic && counted
            ? error + " (gave up after " + std::to_string(job.failures) + " failed attempts)"
            : error;
    VABS_RETURN_IF_ERROR(store->EndAttempt(job.id, job.key, attempt, end, message, final));
    if (!final) {
      SetState(i, JobState::kPending);
      ready.push_front(i);
      return Status::Ok();
    }
    VABS_LOG(Warning) << "job " << job.key.substr(0, 12) << " (" << stage_names[job.stage]
                      << ") failed: " << message;
    SetState(i, JobState::kFailed);
    return BlockDependents(i);
  }

  Status BlockDependents(uint32_t failed) {
    std::vector<uint32_t> stack = {failed};
    while (!stack.empty()) {
      const uint32_t f = stack.back();
      stack.pop_back();
      for (uint32_t d : jobs[f].dependents) {
        if (jobs[d].state != JobState::kPending) continue;
        VABS_RETURN_IF_ERROR(Block(d, f));
        SetState(d, JobState::kFailed);
        stack.push_back(d);
      }
    }
    return Status::Ok();
  }

  // Records job `i` failed because input `input` failed (state change left to the caller
  // during Load, where counts are built afterwards).
  Status Block(uint32_t i, uint32_t input) {
    const std::string error = "blocked: input " + jobs[input].key.substr(0, 12) + " (" +
                              stage_names[jobs[input].stage] + ") failed";
    VABS_RETURN_IF_ERROR(store->MarkBlocked(jobs[i].id, error));
    if (loading) jobs[i].state = JobState::kFailed;  // counts are built after loading
    return Status::Ok();
  }

  Status LoseLease(const std::string& token, const std::string& why,
                   AttemptEnd end = AttemptEnd::kLost) {
    auto it = leases.find(token);
    if (it == leases.end()) return Status::Ok();
    const Lease lease = it->second;
    Unrestore(it->second);
    leases.erase(it);
    DropLease(lease.identity, token);
    VABS_LOG(Warning) << "lease of job " << jobs[lease.job].key.substr(0, 12) << " attempt "
                      << lease.attempt.number << " lost: " << why << "; requeued"
                      << (end == AttemptEnd::kLost ? "" : " (not counted as a failure)");
    return FailAttempt(lease.job, lease.attempt, end, "lost: " + why, false);
  }

  Status ExpireLeases(Clock::time_point now) {
    std::vector<std::string> lost_workers;
    for (const auto& [identity, w] : workers) {
      if (now - w.last_seen > expiry()) lost_workers.push_back(identity);
    }
    for (const auto& identity : lost_workers) {
      Worker& w = workers[identity];
      if (w.registered || !w.leases.empty()) {
        VABS_LOG(Warning) << "worker " << (w.id.empty() ? "(unregistered)" : w.id) << " missed "
                          << options.liveness << " heartbeats";
      }
      VABS_RETURN_IF_ERROR(LoseWorkerLeases(w, "worker " + w.id + " missed its heartbeats"));
      if (w.registered) {
        VABS_RETURN_IF_ERROR(store->UpsertWorker(w.id, w.hostname, w.threads, "lost", w.jobs_done));
      }
      ForgetWorker(identity);
    }
    // Forget old strikes, so a map of one-off peers does not grow for the whole study.
    for (auto it = bad_peers.begin(); it != bad_peers.end();) {
      const bool stale = now >= it->second.banned_until &&
                         now - it->second.last_strike > options.ban_duration;
      it = stale ? bad_peers.erase(it) : std::next(it);
    }
    std::vector<std::pair<std::string, bool>> expired;  // token, restored
    std::vector<std::pair<std::string, int64_t>> timed_out;
    for (const auto& [token, lease] : leases) {
      if (now > lease.deadline) {
        expired.emplace_back(token, lease.restored);
      } else if (lease.run_started != Clock::time_point::max()) {
        const int64_t limit = max_job_s(jobs[lease.job]);
        if (now - lease.run_started > std::chrono::seconds(limit)) {
          timed_out.emplace_back(token, limit);
        }
      }
    }
    for (const auto& [token, restored] : expired) {
      VABS_RETURN_IF_ERROR(
          restored ? LoseLease(token,
                               "not claimed within " + std::to_string(resume_grace().count()) +
                                   " ms of the coordinator's restart",
                               AttemptEnd::kInterrupted)
                   : LoseLease(token, "no heartbeat for this lease"));
    }
    for (const auto& [token, limit] : timed_out) VABS_RETURN_IF_ERROR(TimeOut(token, limit));
    return Status::Ok();
  }

  // A job that runs (and heartbeats) past its limit: a failed attempt, and the worker is told
  // to stop it.
  Status TimeOut(const std::string& token, int64_t limit_s) {
    auto it = leases.find(token);
    if (it == leases.end()) return Status::Ok();
    const Lease lease = it->second;
    Unrestore(it->second);
    leases.erase(it);
    DropLease(lease.identity, token);
    const std::string error = "timed out after " + std::to_string(limit_s) + " s" +
                              (study.max_job_s > 0 ? " (retry.max_job_s of the study)"
                                                   : " (the default limit of its kind; set "
                                                     "retry.max_job_s in the study to change it)");
    if (!lease.identity.empty()) {
      proto::Envelope revoke;
      revoke.mutable_revoke()->add_lease_tokens(token);
      revoke.mutable_revoke()->set_reason(error);
      Queue(lease.identity, revoke);
    }
    return FailAttempt(lease.job, lease.attempt, AttemptEnd::kFailed, error, false);
  }

  // Stopping with jobs still out (`vabs coordinator` on SIGTERM, or workers that did not hand
  // back in time): each holder is told to stop its job (a training keeps its checkpoint and
  // resumes from it), and the attempt ends as interrupted, so the job is pending for the next
  // run of the same command instead of training on for no one.
  Status StopHeldJobs() {
    std::vector<std::string> tokens;
    for (const auto& [token, lease] : leases) tokens.push_back(token);
    for (const auto& token : tokens) {
      auto it = leases.find(token);
      const Lease lease = it->second;
      Unrestore(it->second);
      leases.erase(it);
      DropLease(lease.identity, token);
      if (!lease.identity.empty()) {
        proto::Envelope revoke;
        revoke.mutable_revoke()->add_lease_tokens(token);
        revoke.mutable_revoke()->set_reason("the coordinator is stopping; the job runs again "
                                            "when it is started again");
        Queue(lease.identity, revoke);
      }
      VABS_RETURN_IF_ERROR(FailAttempt(lease.job, lease.attempt, AttemptEnd::kInterrupted,
                                       "interrupted: the coordinator stopped", false));
    }
    if (!tokens.empty()) {
      VABS_LOG(Info) << "stopping: told the workers to stop " << tokens.size() << " jobs";
    }
    return Status::Ok();
  }

  // ---- scheduling --------------------------------------------------------------------------

  // Hands out ready jobs while a worker can take one: an idle worker first; a queue slot
  // (prefetch) only when no idle worker waits.
  Status AssignReadyJobs(Clock::time_point now) {
    while (HasReadyJob()) {
      std::string identity;
      Worker* w = PickWorker(&identity);
      if (w == nullptr) break;
      VABS_RETURN_IF_ERROR(Assign(PickReadyJob(), identity, *w, now));
      OfferSlots(identity, *w);
    }
    return Status::Ok();
  }

  bool HasReadyJob() {
    while (!ready.empty() && jobs[ready.front()].state != JobState::kPending) ready.pop_front();
    return !ready.empty();
  }

  // The scheduler's choice point: which ready job goes out next (call after HasReadyJob):
  // the front of the ReadyQueue (longest remaining path first, scheduler.h).
  uint32_t PickReadyJob() {
    const uint32_t i = ready.front();
    ready.pop_front();
    return i;
  }

  // The worker that gets the next job: the longest-idle worker, else one with a free queue
  // slot (round robin); nullptr if none can take one.
  Worker* PickWorker(std::string* identity) {
    while (!idle.empty()) {
      *identity = idle.front();
      idle.pop_front();
      auto it = workers.find(*identity);
      if (it == workers.end()) continue;
      Worker& w = it->second;
      w.in_idle_queue = false;
      if (!w.registered) continue;
      if (w.leases.empty()) return &w;
      OfferSlots(*identity, w);  // no longer idle: maybe a queue slot
    }
    while (!prefetch.empty()) {
      *identity = prefetch.front();
      prefetch.pop_front();
      auto it = workers.find(*identity);
      if (it == workers.end()) continue;
      Worker& w = it->second;
      w.in_prefetch_queue = false;
      if (w.registered && static_cast<int>(w.leases.size()) < w.capacity) return &w;
    }
    return nullptr;
  }

  // Lists a worker where its free capacity belongs: idle, or a free queue slot.
  void OfferSlots(const std::string& identity, Worker& w) {
    if (!w.registered) return;
    const int held = static_cast<int>(w.leases.size());
    if (held == 0) {
      if (!w.in_idle_queue) idle.push_back(identity);
      w.in_idle_queue = true;
    } else if (held < w.capacity) {
      if (!w.in_prefetch_queue) prefetch.push_back(identity);
      w.in_prefetch_queue = true;
    }
  }

  // No worker idles while another hoards: with nothing ready and workers idle, ask workers
  // that have jobs queued (not started) to hand one back each, for the idle ones.
  void RebalanceQueuedJobs() {
    if (options.prefetch == 0 || HasReadyJob()) return;
    int64_t idle_workers = 0;
    for (const auto& identity : idle) {
      auto it = workers.find(identity);
      idle_workers += it != workers.end() && it->second.registered && it->second.leases.empty();
    }
    if (idle_workers == 0) return;
    std::vector<std::pair<std::string, Lease*>> candidates;  // holder, a queued lease
    for (auto& [identity, w] : workers) {
      for (size_t k = w.leases.size(); k-- > 1;) {
        auto it = leases.find(w.leases[k]);
        if (it == leases.end()) continue;
        if (it->second.revoking)
          --idle_workers;  // already asked for
        else
          candidates.emplace_back(identity, &it->second);
      }
    }
    std::map<std::string, proto::Envelope> asks;
    for (auto& [identity, lease] : candidates) {
      if (idle_workers <= 0) break;
      lease->revoking = true;
      auto& env = asks[identity];
      env.mutable_revoke()->set_only_queued(true);
      env.mutable_revoke()->set_reason("a worker is idle: hand back a job you have not started");
      env.mutable_revoke()->add_lease_tokens(lease->attempt.lease_token);
      --idle_workers;
    }
    for (const auto& [identity, env] : asks) Queue(identity, env);
  }

  Status Assign(uint32_t i, const std::string& identity, Worker& w, Clock::time_point now) {
    Job& job = jobs[i];
    VABS_ASSIGN_OR_RETURN(std::string spec_bytes, store->LoadSpecBytes(job.id));
    proto::Envelope env;
    auto* assign = env.mutable_assign();
    if (!assign->mutable_job()->ParseFromString(spec_bytes)) {
      return Status::Corruption(options.db_path + ": the stored spec of job " + job.key +
                                " does not parse");
    }
    const int attempt = job.attempts + 1;
    char token[17];
    std::snprintf(token, sizeof(token), "%016llx", static_cast<unsigned long long>(token_rng()));
    VABS_RETURN_IF_ERROR(store->MarkRunning(job.id, attempt, w.id, token));
    job.attempts = attempt;
    job.lease = token;
    w.leases.push_back(token);
    Lease& lease = leases[token] =
        Lease{i, identity, Attempt{attempt, w.id, token, store->now(), {}}, now + expiry()};
    SetLabels(assign->job().labels(), &lease);
    MarkRunning(w, now);
    SetState(i, JobState::kRunning);
    assign->set_lease_token(token);
    assign->set_attempt(attempt);
    assign->set_store_root(options.store_root);
    Queue(identity, env);
    return Status::Ok();
  }

  Status FinishStudy() {
    VABS_RETURN_IF_ERROR(FlushProgress(Clock::now(), /*force=*/true));
    VABS_RETURN_IF_ERROR(store->FinishStudy(study_id));
    for (const auto& [identity, w] : workers) {
      if (w.registered) {
        VABS_RETURN_IF_ERROR(store->UpsertWorker(w.id, w.hostname, w.threads, "gone", w.jobs_done));
      }
    }
    VABS_RETURN_IF_ERROR(store->Commit());
    for (const auto& [identity, w] : workers) Queue(identity, StudyOver());
    SendOutbox();
    VABS_LOG(Info) << "study " << study.name << " finished: " << counts.done << " done, "
                   << counts.failed << " failed (" << iterations << " loop iterations, " << commits
                   << " commits; " << drain_s << " s in drain, " << commit_s << " s in commit, "
                   << send_s << " s in send)";
    return Status::Ok();
  }

  proto::Envelope StudyOver() const {
    proto::Envelope bye;
    bye.mutable_shutdown()->set_reason("study " + study.name + " is over");
    return bye;
  }

  // After the study: answer every message with "study over" for options.linger, so a worker
  // that connects late exits 0 instead of retrying against a closed port.
  void Linger() {
    if (options.linger.count() <= 0) return;
    const auto until = Clock::now() + options.linger;
    int64_t told = 0;
    while (Clock::now() < until) {
      if (options.stop != nullptr && options.stop->load()) break;
      zmq::pollitem_t items[] = {{router.handle(), 0, ZMQ_POLLIN, 0}};
      try {
        zmq::poll(items, 1, Millis(50));
      } catch (const zmq::error_t&) {
      }
      if (!(items[0].revents & ZMQ_POLLIN)) continue;
      for (int n = 0; n < 4096; ++n) {
        std::vector<zmq::message_t> frames;
        zmq::recv_result_t got;
        try {
          got = zmq::recv_multipart(router, std::back_inserter(frames), zmq::recv_flags::dontwait);
        } catch (const zmq::error_t&) {
          continue;
        }
        if (!got) break;
        if (frames.size() != 2) continue;
        auto env = DecodeEnvelope(frames[1].to_string_view());
        if (!env.ok() || env->protocol_version() != kProtocolVersion) continue;
        const std::string identity = frames[0].to_string();
        if (env->has_result()) {
          proto::Envelope ack;
          ack.mutable_ack()->set_lease_token(env->result().lease_token());
          Queue(identity, ack);
        }
        Queue(identity, StudyOver());
        ++told;
      }
      SendOutbox();
    }
    if (told > 0) VABS_LOG(Info) << "told " << told << " late messages that the study is over";
  }

  // ---- bookkeeping -------------------------------------------------------------------------

  // Ranks the ready jobs by their longest remaining path to a sink (scheduler.h), with each
  // job's static estimate scaled by what the finished jobs of its stage took.
  void UpdatePriorities() {
    std::vector<double> cost(jobs.size());
    for (size_t i = 0; i < jobs.size(); ++i) {
      const StageCost& c = stage_cost[jobs[i].stage];
      if (c.n == 0) {
        cost[i] = jobs[i].cost_s;
      } else if (c.estimated_s > 0) {
        cost[i] = jobs[i].cost_s * c.measured_s / c.estimated_s;
      } else {
        cost[i] = c.measured_s / static_cast<double>(c.n);
      }
    }
    ready.SetPriorities(RemainingPathSeconds(
        cost, [this](size_t i) -> const std::vector<uint32_t>& { return jobs[i].dependents; }));
  }

  void SetState(uint32_t i, JobState state) {
    Count(jobs[i], -1);
    jobs[i].state = state;
    Count(jobs[i], +1);
    if (adaptive && (state == JobState::kDone || state == JobState::kFailed)) adaptive->Ended(i);
  }

  // Adaptive seeds: once a variant's evaluations have all ended, maybe more training seeds
  // (adaptive_seeds.h); their jobs join the DAG in this iteration's transaction.
  Status GrowSeeds() {
    if (!adaptive || !adaptive->WantsDecision()) return Status::Ok();
    VABS_RETURN_IF_ERROR(store->Begin());
    VABS_ASSIGN_OR_RETURN(std::vector<proto::JobSpec> added,
                          adaptive->Grow(store->db(), study_id, store->now()));
    if (added.empty()) return Status::Ok();
    VABS_ASSIGN_OR_RETURN(std::vector<StoredJob> rows, store->AddJobs(study_id, added));
    const std::vector<JobWork> work = WorkOfPlan(added);
    for (size_t k = 0; k < added.size(); ++k) {
      const proto::JobSpec& spec = added[k];
      const uint32_t i = static_cast<uint32_t>(jobs.size());
      Job job;
      job.id = rows[k].id;
      job.key = spec.key();
      job.seed = spec.seed();
      job.state = rows[k].state;
      job.attempts = rows[k].attempts;
      job.failures = rows[k].failures;
      job.cost_s = EstimateSeconds(work[k]);
      auto stage = std::find(stage_names.begin(), stage_names.end(), spec.labels().stage());
      job.stage = static_cast<uint8_t>(stage - stage_names.begin());
      if (stage == stage_names.end()) {
        stage_names.push_back(spec.labels().stage());
        stage_counts.emplace_back();
        stage_cost.emplace_back();
      }
      // Inputs: the variant's abstraction (planned at the start) or a job added just now.
      for (const auto& input : spec.input_keys()) {
        for (uint32_t j = static_cast<uint32_t>(jobs.size()); j-- > 0;) {
          if (jobs[j].key != input) continue;
          job.inputs.push_back(j);
          jobs[j].dependents.push_back(i);
          if (jobs[j].state != JobState::kDone) ++job.waiting_inputs;
          break;
        }
      }
      jobs.push_back(std::move(job));
      Count(jobs[i], +1);
      adaptive->Track(i, spec.labels(), jobs[i].state == JobState::kDone);
      if (jobs[i].state == JobState::kPending && jobs[i].waiting_inputs == 0) ready.push_back(i);
    }
    UpdatePriorities();
    return Status::Ok();
  }

  void Count(const Job& job, int delta) {
    for (StateCounts* c : {&counts, &stage_counts[job.stage]}) {
      switch (job.state) {
        case JobState::kPending:
          c->pending += delta;
          break;
        case JobState::kRunning:
          c->running += delta;
          break;
        case JobState::kDone:
          c->done += delta;
          break;
        case JobState::kFailed:
          c->failed += delta;
          break;
      }
    }
  }

  void CountEvent(const std::string& kind, const std::string& detail) {
    const int64_t n = ++events_total[kind];
    ++events_pending[kind];
    // Log the first few of each kind, then every 1000th: a flood must not flood the log.
    if (n <= 5 || n % 1000 == 0) {
      VABS_LOG(Warning) << "refused input #" << n << " of kind " << kind << ": " << detail;
    }
  }

  void QueueHeartbeats() {
    proto::Envelope hb;
    hb.mutable_heartbeat();
    const std::string frame = EncodeEnvelope(hb);
    for (const auto& [identity, w] : workers) outbox.emplace_back(identity, frame);
  }

  void Queue(const std::string& identity, const proto::Envelope& env) {
    outbox.emplace_back(identity, EncodeEnvelope(env));
  }

  void SendOutbox() {
    for (auto& [identity, frame] : outbox) {
      try {
        router.send(zmq::buffer(identity), zmq::send_flags::sndmore | zmq::send_flags::dontwait);
        router.send(zmq::buffer(frame), zmq::send_flags::dontwait);
      } catch (const zmq::error_t& e) {
        CountEvent("send_error", e.what());
      }
    }
    outbox.clear();
  }

  void Publish(Clock::time_point now) {
    rate_samples.emplace_back(now, counts.done);
    while (rate_samples.size() > 2 && now - rate_samples.front().first > std::chrono::seconds(5)) {
      rate_samples.pop_front();
    }
    Snapshot s;
    s.study = study.name;
    s.jobs = counts;
    for (size_t i = 0; i < stage_names.size(); ++i) s.by_stage[stage_names[i]] = stage_counts[i];
    s.imported = imported;
    for (const auto& [identity, w] : workers) s.workers_alive += w.registered ? 1 : 0;
    for (const auto& [kind, n] : events_total) s.protocol_errors += n;
    s.peers_banned = peers_banned;
    if (curve) {
      s.curve = true;
      s.curve_accepted = static_cast<int64_t>(curve->zap().accepted());
      s.curve_refused = static_cast<int64_t>(curve->zap().refused());
      s.handshake_failures = static_cast<int64_t>(curve->monitor().handshake_failures());
    }
    const double window = std::chrono::duration<double>(now - rate_samples.front().first).count();
    s.jobs_per_s = CompletionRate(counts.done - rate_samples.front().second, window,
                                  counts.done - done_at_start,
                                  std::chrono::duration<double>(now - started).count());
    const int64_t left = counts.pending + counts.running;
    if (left == 0)
      s.eta_s = 0;
    else if (s.jobs_per_s > 0)
      s.eta_s = left / s.jobs_per_s;
    s.elapsed_s = std::chrono::duration<double>(now - started).count();
    s.finished = Finished();
    s.stopping = stopping;
    // Jobs started on their workers (a queued lease waits behind its worker's running job).
    std::vector<const Lease*> started_leases;
    for (const auto& [token, lease] : leases) {
      if (lease.run_started != Clock::time_point::max()) started_leases.push_back(&lease);
    }
    std::sort(started_leases.begin(), started_leases.end(),
              [](const Lease* a, const Lease* b) { return a->job < b->job; });
    s.queued = static_cast<int64_t>(leases.size() - started_leases.size());
    for (const Lease* lease : started_leases) {
      const Job& job = jobs[lease->job];
      RunningJob& r = s.running.emplace_back();
      r.key = job.key;
      r.stage = stage_names[job.stage];
      r.variant = lease->variant;
      r.training_seed = lease->training_seed;
      r.worker = lease->attempt.worker;
      r.attempt = lease->attempt.number;
      if (!lease->has_progress) continue;
      const ProgressRow& p = lease->progress;
      r.has_progress = true;
      r.step = p.step;
      r.total_steps = p.total_steps;
      r.loss = p.loss;
      r.samples_per_s = p.samples_per_s;
      r.eta_s = p.eta_s;
      r.age_s = std::chrono::duration<double>(now - lease->progress_at).count();
    }
    {
      std::lock_guard<std::mutex> lock(snapshot_mu);
      last_snapshot = s;
    }
    if (options.on_tick) options.on_tick(s);
  }
};

Coordinator::Coordinator(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Coordinator::~Coordinator() = default;

Result<std::unique_ptr<Coordinator>> Coordinator::Create(CoordinatorOptions options,
                                                         StudyInput study) {
  auto impl = std::make_unique<Impl>();
  impl->options = std::move(options);
  impl->study = std::move(study);
  if (impl->study.max_attempts <= 0) impl->study.max_attempts = 3;
  VABS_RETURN_IF_ERROR(impl->Load());
  VABS_RETURN_IF_ERROR(impl->Bind());
  impl->Publish(Clock::now());
  return std::unique_ptr<Coordinator>(new Coordinator(std::move(impl)));
}

std::string Coordinator::endpoint() const { return impl_->endpoint; }
Status Coordinator::Run() { return impl_->Run(); }

Snapshot Coordinator::snapshot() const {
  std::lock_guard<std::mutex> lock(impl_->snapshot_mu);
  return impl_->last_snapshot;
}

double Coordinator::PeakRssMb() {
  struct rusage usage;
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss / 1024.0;  // KiB on Linux
}

double CompletionRate(int64_t done_in_window, double window_s, int64_t done_in_run, double run_s) {
  if (window_s > 0.2 && done_in_window > 0) return static_cast<double>(done_in_window) / window_s;
  if (run_s > 0.2 && done_in_run > 0) return static_cast<double>(done_in_run) / run_s;
  return 0.0;
}

}  // namespace vabs::coordinator
