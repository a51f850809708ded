// The coordinator's loop: one poll with a timeout equal to the shortest timer; every state
// change of an iteration is committed in one transaction before that iteration's replies go
// out ("a state change is committed before it is sent").
#include "coordinator/coordinator.h"

#include <sys/resource.h>

#include <algorithm>
#include <deque>
#include <mutex>
#include <random>
#include <unordered_map>
#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "coordinator/adaptive_seeds.h"
#include "coordinator/cost_model.h"
#include "coordinator/curve_auth.h"
#include "coordinator/scheduler.h"
#include "coordinator/state_store.h"
#include "shared/artifact_store.h"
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
  std::string identity;  // ROUTER identity of the holder; empty after a restart
  Attempt attempt;
  Clock::time_point deadline;
};

struct Worker {
  std::string id;  // from READY, for the file and the logs
  std::string hostname;
  int threads = 1;
  bool registered = false;          // sent READY to this coordinator
  int capacity = 1;                 // leases it may hold: its threads + the prefetch
  std::vector<std::string> leases;  // running first, then queued on the worker
  Clock::time_point last_seen;
  int64_t jobs_done = 0;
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
  std::deque<std::string> waiting;  // identities of idle workers (may hold stale entries)
  StateCounts counts;
  std::vector<StateCounts> stage_counts;
  int64_t imported = 0;
  bool loading = true;
  int64_t iterations = 0, commits = 0;
  double drain_s = 0, commit_s = 0, send_s = 0;
  std::map<std::string, int64_t> events_pending, events_total;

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
  std::deque<std::pair<Clock::time_point, int64_t>> rate_samples;
  mutable std::mutex snapshot_mu;
  Snapshot last_snapshot;

  Millis expiry() const { return options.heartbeat_interval * options.liveness; }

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
        // A lease from before a restart: its worker may still deliver; if not, it expires.
        job.lease = row.lease_token;
        leases[row.lease_token] = Lease{
            it->second, "", Attempt{row.attempts, row.worker, row.lease_token, row.started_at},
            now + expiry()};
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
                   << " failed, " << leases.size() << " leases to resume";
    return Status::Ok();
  }

  Status ImportFromArtifactStore() {
    if (options.store_root.empty()) return Status::Ok();
    const ArtifactStore artifacts(options.store_root);
    for (auto& job : jobs) {
      if (job.state == JobState::kDone || job.state == JobState::kFailed) continue;
      if (job.state == JobState::kRunning) continue;
      auto result = artifacts.Load(job.key);
      if (result.status().code() == StatusCode::kNotFound) continue;
      if (result.ok() && result->applied_seed() != job.seed) {
        result =
            Status::Corruption(artifacts.KeyDir(job.key) + ": applied seed differs from the spec");
      }
      if (!result.ok()) {
        VABS_LOG(Warning) << result.status().ToString() << "; the job runs again";
        continue;
      }
      VABS_RETURN_IF_ERROR(store->ImportDone(job.id, job.key, *result));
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
    auto next_heartbeat = started;
    auto next_expiry = started + options.heartbeat_interval / 2;
    auto next_tick = started;
    // Group commit: the first change opens a transaction, which is committed (and the replies
    // it covers sent) at most commit_window later, so one commit carries many jobs.
    auto commit_due = Clock::time_point::max();
    while (!Finished()) {
      if (options.stop != nullptr && options.stop->load()) {
        VABS_RETURN_IF_ERROR(store->Commit());
        Publish(Clock::now());
        return Status::Cancelled("stopped with " + std::to_string(counts.pending + counts.running) +
                                 " jobs left; run the same command again to resume");
      }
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
      VABS_RETURN_IF_ERROR(AssignReadyJobs(now));
      VABS_RETURN_IF_ERROR(store->AddProtocolEvents(events_pending));
      events_pending.clear();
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
        Publish(now);
        next_tick = now + options.tick_interval;
      }
    }
    VABS_RETURN_IF_ERROR(FinishStudy());
    Publish(Clock::now());
    return Status::Ok();
  }

  bool Finished() const { return counts.pending == 0 && counts.running == 0; }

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
    for (const auto& token : std::vector<std::string>(w->second.leases)) {
      VABS_RETURN_IF_ERROR(LoseLease(token, "worker " + w->second.id + " was dropped"));
    }
    if (w->second.registered) {
      VABS_RETURN_IF_ERROR(store->UpsertWorker(w->second.id, w->second.hostname,
                                               w->second.threads, "dropped", w->second.jobs_done));
    }
    workers.erase(identity);
    return Status::Ok();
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
    Worker& worker = Touch(identity, now);
    switch (env.body_case()) {
      case proto::Envelope::kReady:
        return OnReady(identity, worker, env.ready());
      case proto::Envelope::kHeartbeat:
        return OnHeartbeat(identity, worker, env.heartbeat().lease_token());
      case proto::Envelope::kProgress:
        return OnHeartbeat(identity, worker, env.progress().lease_token());
      case proto::Envelope::kResult:
        return OnResult(identity, worker, env.result());
      case proto::Envelope::kRelease:
        return OnRelease(identity, worker, env.release());
      default:
        CountEvent("unexpected_message", BodyName(env));
        return Status::Ok();
    }
  }

  // Any message counts as a heartbeat of its sender and of the lease it holds.
  Worker& Touch(const std::string& identity, Clock::time_point now) {
    Worker& w = workers[identity];
    w.last_seen = now;
    for (const auto& token : w.leases) {
      auto it = leases.find(token);
      if (it != leases.end()) it->second.deadline = now + expiry();
    }
    return w;
  }

  Status OnReady(const std::string& identity, Worker& w, const proto::Ready& ready) {
    // READY while holding leases: the worker restarted and lost those jobs.
    for (const auto& token : std::vector<std::string>(w.leases)) {
      VABS_RETURN_IF_ERROR(LoseLease(token, "worker " + w.id + " restarted"));
    }
    w.leases.clear();
    const bool fresh = !w.registered;
    w.registered = true;
    w.id = ready.worker_id();
    w.hostname = ready.hostname();
    w.threads = std::max(1, ready.threads());
    w.capacity = w.threads + options.prefetch;
    if (fresh) {
      VABS_LOG(Info) << "worker " << w.id << " ready (" << ready.code_version() << ")";
    }
    VABS_RETURN_IF_ERROR(store->UpsertWorker(w.id, w.hostname, w.threads, "idle", w.jobs_done));
    for (int i = 0; i < w.capacity; ++i) waiting.push_back(identity);
    return Status::Ok();
  }

  Status OnHeartbeat(const std::string& identity, Worker& w, const std::string& token) {
    if (!token.empty() && std::find(w.leases.begin(), w.leases.end(), token) == w.leases.end()) {
      // A worker reconnected (new identity) or we restarted: re-bind a lease it still holds.
      auto it = leases.find(token);
      if (it != leases.end()) {
        DropLease(it->second.identity, token);
        it->second.identity = identity;
        it->second.deadline = w.last_seen + expiry();
        w.leases.push_back(token);
      }
    }
    if (!w.registered && token.empty()) AskToRegister(identity);
    return Status::Ok();
  }

  Status OnResult(const std::string& identity, Worker& w, const proto::Result& msg) {
    auto it = leases.find(msg.lease_token());
    DropLease(identity, msg.lease_token());
    if (it == leases.end()) {
      CountEvent("stale_result", "lease " + msg.lease_token() + " is not current");
    } else {
      const Lease lease = it->second;
      leases.erase(it);
      Job& job = jobs[lease.job];
      const proto::JobResult& r = msg.result();
      std::string rejected;
      if (r.key() != job.key)
        rejected = "result names key " + r.key().substr(0, 12);
      else if (r.applied_seed() != job.seed) {
        rejected = "applied seed " + std::to_string(r.applied_seed()) + " is not the job's " +
                   std::to_string(job.seed);
      }
      if (!rejected.empty()) {
        CountEvent("rejected_result", rejected);
        VABS_RETURN_IF_ERROR(FailAttempt(lease.job, lease.attempt, AttemptEnd::kFailed,
                                         "result rejected: " + rejected, false));
      } else if (r.ok()) {
        VABS_RETURN_IF_ERROR(Complete(lease.job, lease.attempt, w, r));
      } else {
        VABS_RETURN_IF_ERROR(FailAttempt(lease.job, lease.attempt, AttemptEnd::kFailed, r.error(),
                                         r.failure() == proto::DETERMINISTIC));
      }
    }
    // The result frees the worker: it is ready for the next job without another READY.
    if (w.registered)
      waiting.push_back(identity);
    else
      AskToRegister(identity);
    return Status::Ok();
  }

  Status OnRelease(const std::string& identity, Worker& w, const proto::Release& msg) {
    auto it = leases.find(msg.lease_token());
    if (it != leases.end()) {
      const Lease lease = it->second;
      leases.erase(it);
      VABS_LOG(Info) << "job " << jobs[lease.job].key.substr(0, 12) << " released by " << w.id
                     << " (" << msg.reason() << "); requeued, not counted as a failure";
      VABS_RETURN_IF_ERROR(FailAttempt(lease.job, lease.attempt, AttemptEnd::kPreempted,
                                       "preempted: " + msg.reason(), false));
    }
    DropLease(identity, msg.lease_token());
    // It is leaving: whatever else it held goes back too, as a preemption.
    for (const auto& token : std::vector<std::string>(w.leases)) {
      auto other = leases.find(token);
      if (other == leases.end()) continue;
      const Lease lease = other->second;
      leases.erase(other);
      VABS_RETURN_IF_ERROR(FailAttempt(lease.job, lease.attempt, AttemptEnd::kPreempted,
                                       "preempted: " + msg.reason(), false));
    }
    VABS_RETURN_IF_ERROR(store->UpsertWorker(w.id, w.hostname, w.threads, "gone", w.jobs_done));
    workers.erase(identity);  // it is leaving
    return Status::Ok();
  }

  void DropLease(const std::string& identity, const std::string& token) {
    auto w = workers.find(identity);
    if (w == workers.end()) return;
    auto& held = w->second.leases;
    held.erase(std::remove(held.begin(), held.end(), token), held.end());
  }

  void AskToRegister(const std::string& identity) {
    proto::Envelope reply;
    reply.mutable_idle()->set_retry_ms(0);  // "send READY"
    Queue(identity, reply);
  }

  // ---- job state changes (each recorded in the batch transaction) --------------------------

  Status Complete(uint32_t i, const Attempt& attempt, Worker& w, const proto::JobResult& r) {
    Job& job = jobs[i];
    VABS_RETURN_IF_ERROR(store->MarkDone(job.id, job.key, attempt, r));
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
    if (end != AttemptEnd::kPreempted) ++job.failures;
    const bool final = deterministic || job.failures >= study.max_attempts;
    const std::string message =
        final && !deterministic && end != AttemptEnd::kPreempted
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

  Status LoseLease(const std::string& token, const std::string& why) {
    auto it = leases.find(token);
    if (it == leases.end()) return Status::Ok();
    const Lease lease = it->second;
    leases.erase(it);
    DropLease(lease.identity, token);
    VABS_LOG(Warning) << "lease of job " << jobs[lease.job].key.substr(0, 12) << " attempt "
                      << lease.attempt.number << " lost: " << why << "; requeued";
    return FailAttempt(lease.job, lease.attempt, AttemptEnd::kLost, "lost: " + why, false);
  }

  Status ExpireLeases(Clock::time_point now) {
    std::vector<std::string> lost_workers;
    for (const auto& [identity, w] : workers) {
      if (now - w.last_seen > expiry()) lost_workers.push_back(identity);
    }
    for (const auto& identity : lost_workers) {
      Worker& w = workers[identity];
      VABS_LOG(Warning) << "worker " << (w.id.empty() ? "(unregistered)" : w.id) << " missed "
                        << options.liveness << " heartbeats";
      for (const auto& token : std::vector<std::string>(w.leases)) {
        VABS_RETURN_IF_ERROR(LoseLease(token, "worker " + w.id + " missed its heartbeats"));
      }
      if (w.registered) {
        VABS_RETURN_IF_ERROR(store->UpsertWorker(w.id, w.hostname, w.threads, "lost", w.jobs_done));
      }
      workers.erase(identity);
    }
    // Forget old strikes, so a map of one-off peers does not grow for the whole study.
    for (auto it = bad_peers.begin(); it != bad_peers.end();) {
      const bool stale = now >= it->second.banned_until &&
                         now - it->second.last_strike > options.ban_duration;
      it = stale ? bad_peers.erase(it) : std::next(it);
    }
    std::vector<std::string> expired;
    for (const auto& [token, lease] : leases) {
      if (now > lease.deadline) expired.push_back(token);
    }
    for (const auto& token : expired) {
      VABS_RETURN_IF_ERROR(LoseLease(token, "no heartbeat for this lease"));
    }
    return Status::Ok();
  }

  Status AssignReadyJobs(Clock::time_point now) {
    while (!waiting.empty() && !ready.empty()) {
      const std::string identity = waiting.front();
      waiting.pop_front();
      auto w = workers.find(identity);
      if (w == workers.end() || !w->second.registered ||
          static_cast<int>(w->second.leases.size()) >= w->second.capacity) {
        continue;
      }
      uint32_t i = ready.front();
      ready.pop_front();
      if (jobs[i].state != JobState::kPending) {
        waiting.push_front(identity);
        continue;
      }
      VABS_RETURN_IF_ERROR(Assign(i, identity, w->second, now));
    }
    return Status::Ok();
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
    leases[token] = Lease{i, identity, Attempt{attempt, w.id, token, store->now()}, now + expiry()};
    SetState(i, JobState::kRunning);
    assign->set_lease_token(token);
    assign->set_attempt(attempt);
    assign->set_store_root(options.store_root);
    Queue(identity, env);
    return Status::Ok();
  }

  Status FinishStudy() {
    VABS_RETURN_IF_ERROR(store->FinishStudy(study_id));
    for (const auto& [identity, w] : workers) {
      if (w.registered) {
        VABS_RETURN_IF_ERROR(store->UpsertWorker(w.id, w.hostname, w.threads, "gone", w.jobs_done));
      }
    }
    VABS_RETURN_IF_ERROR(store->Commit());
    proto::Envelope bye;
    bye.mutable_shutdown();
    for (const auto& [identity, w] : workers) Queue(identity, bye);
    SendOutbox();
    VABS_LOG(Info) << "study " << study.name << " finished: " << counts.done << " done, "
                   << counts.failed << " failed (" << iterations << " loop iterations, " << commits
                   << " commits; " << drain_s << " s in drain, " << commit_s << " s in commit, "
                   << send_s << " s in send)";
    return Status::Ok();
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
    if (window > 0.2) s.jobs_per_s = (counts.done - rate_samples.front().second) / window;
    const int64_t left = counts.pending + counts.running;
    if (left == 0)
      s.eta_s = 0;
    else if (s.jobs_per_s > 0)
      s.eta_s = left / s.jobs_per_s;
    s.elapsed_s = std::chrono::duration<double>(now - started).count();
    s.finished = Finished();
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

}  // namespace vabs::coordinator
