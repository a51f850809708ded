// The coordinator's ZeroMQ adapter: one poll loop with a timeout equal to the shortest timer.
// It reads frames, passes them through the peer guard (peer_guard.h) to the state machine
// (dispatcher.h), writes what that decided into one batch transaction, and sends the replies
// once it is committed ("a state change is committed before it is sent").
#include "coordinator/coordinator.h"

#include <sys/resource.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <deque>
#include <mutex>
#include <random>
#include <unordered_map>
#include <variant>
#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "coordinator/actions.h"
#include "coordinator/adaptive_seeds.h"
#include "coordinator/cost_model.h"
#include "coordinator/curve_auth.h"
#include "coordinator/dispatcher.h"
#include "coordinator/peer_guard.h"
#include "results/state_store.h"
#include "shared/artifact_store.h"
#include "shared/log.h"
#include "shared/wire.h"

namespace vabs::coordinator {
namespace {

using Millis = std::chrono::milliseconds;

// The socket options of the coordinator side, in one place; CURVE (if any) is set up on the
// socket before this, and bind after. A frame over kMaxFrameBytes makes libzmq drop the peer.
void ConfigureRouter(zmq::socket_t& router) {
  router.set(zmq::sockopt::maxmsgsize, kMaxFrameBytes);
  router.set(zmq::sockopt::linger, 1000);
  router.set(zmq::sockopt::sndhwm, 100000);
  router.set(zmq::sockopt::rcvhwm, 100000);
}

// The CURVE public key the ZAP handler put on a frame ("" without CURVE). The raw call: the
// cppzmq wrapper throws when the property is missing, which is every frame without CURVE.
std::string PeerKey(zmq::message_t& frame) {
  const char* key = zmq_msg_gets(frame.handle(), "User-Id");
  return key == nullptr ? std::string() : std::string(key);
}

proto::Envelope Reject(const std::string& reason) {
  proto::Envelope reply;
  reply.mutable_reject()->set_reason(reason);
  return reply;
}

Millis ResumeGrace(const CoordinatorOptions& o) {
  return o.resume_grace.count() > 0 ? o.resume_grace
                                    : Millis(32000) + 2 * o.heartbeat_interval * o.liveness;
}

PeerGuardOptions GuardOptions(const CoordinatorOptions& o) {
  PeerGuardOptions g;
  g.max_bad_frames = o.max_bad_frames;
  g.ban_duration = o.ban_duration;
  g.messages_per_s = o.max_messages_per_s > 0
                         ? o.max_messages_per_s
                         : 20.0 + 4.0 * 1000.0 / std::max<int64_t>(1, o.heartbeat_interval.count());
  return g;
}

}  // namespace

struct Coordinator::Impl {
  Impl(CoordinatorOptions o, StudyInput s)
      : options(std::move(o)), study(std::move(s)), guard(GuardOptions(options)) {}

  CoordinatorOptions options;
  StudyInput study;
  std::unique_ptr<results::StateStore> store;
  int64_t study_id = 0;
  std::unique_ptr<AdaptiveSeeds> adaptive;  // with seeds { ... } in the spec
  std::unique_ptr<Dispatcher> dispatcher;   // made by Load
  PeerGuard guard;
  bool stopping = false;
  Clock::time_point stop_deadline;
  int64_t iterations = 0, commits = 0;
  double drain_s = 0, commit_s = 0, send_s = 0;
  std::map<std::string, int64_t> events_pending, events_total;
  // Progress accepted since the last write to job_progress, by jobs.id (key, row).
  std::unordered_map<int64_t, std::pair<std::string, results::ProgressRow>> progress_pending;
  Clock::time_point next_progress_flush;

  zmq::context_t context{1};
  zmq::socket_t router;
  // After the socket (HandshakeMonitor's lifetime rule); before it, the context (ZapHandler's).
  std::unique_ptr<CurveServerAuth> curve;
  std::string endpoint;
  std::vector<std::pair<std::string, std::string>> outbox;  // identity, frame; after commit

  Clock::time_point started = Clock::now();
  int64_t done_at_start = 0;  // jobs already done (earlier runs, the store) when Run began
  std::deque<std::pair<Clock::time_point, int64_t>> rate_samples;
  mutable std::mutex snapshot_mu;
  Snapshot last_snapshot;

  JobTable& jobs() { return dispatcher->jobs(); }

  // ---- setup -------------------------------------------------------------------------------

  Status Load() {
    VABS_ASSIGN_OR_RETURN(store, results::StateStore::Open(options.db_path));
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
    DispatcherOptions d;
    d.heartbeat_interval = options.heartbeat_interval;
    d.liveness = options.liveness;
    d.resume_grace = ResumeGrace(options);
    d.prefetch = options.prefetch;
    d.max_job_s = study.max_job_s;
    d.max_attempts = study.max_attempts;
    d.token_seed = std::random_device{}() ^ (uint64_t{std::random_device{}()} << 32);
    dispatcher = std::make_unique<Dispatcher>(d, adaptive.get());
    std::vector<double> cost_s;
    cost_s.reserve(study.jobs.size());
    for (const JobWork& work : WorkOfPlan(study.jobs)) cost_s.push_back(EstimateSeconds(work));
    // The specs live in the file now; keep only the scheduling state in memory. Each spec is
    // freed once it is in the table, so the two are never in memory whole at once.
    jobs().Reserve(study.jobs.size());
    for (size_t i = 0; i < study.jobs.size(); ++i) {
      jobs().AddPlanned(study.jobs[i], cost_s[i]);
      proto::JobSpec().Swap(&study.jobs[i]);
    }
    study.jobs.clear();
    study.jobs.shrink_to_fit();

    VABS_ASSIGN_OR_RETURN(std::vector<results::StoredJob> rows, store->LoadJobs(study_id));
    const auto now = Clock::now();
    for (const auto& row : rows) {
      const std::optional<uint32_t> i = dispatcher->Restore(row, now);
      if (!i || row.state != results::JobState::kRunning) continue;
      proto::JobSpec spec;
      auto bytes = store->LoadSpecBytes(row.id);
      if (bytes.ok() && spec.ParseFromString(*bytes)) {
        dispatcher->SetLabels(row.lease_token, spec.labels());
      }
    }
    rows = {};
    VABS_RETURN_IF_ERROR(ImportFromArtifactStore());
    dispatcher->FinishBuilding();
    VABS_RETURN_IF_ERROR(Carry());
    VABS_RETURN_IF_ERROR(store->Commit());
    const StateCounts& counts = jobs().counts();
    VABS_LOG(Info) << "study " << study.name << ": " << jobs().size() << " jobs, " << counts.done
                   << " done (" << jobs().imported() << " from the artifact store), "
                   << counts.failed << " failed, " << dispatcher->leases().size()
                   << " leases to resume (grace " << ResumeGrace(options).count() << " ms)";
    return Status::Ok();
  }

  // Jobs whose verified result is in the artifact store are done without running, including
  // those the file says are running: a worker stored the result, and the coordinator died
  // before it committed the RESULT.
  Status ImportFromArtifactStore() {
    if (options.store_root.empty()) return Status::Ok();
    const ArtifactStore artifacts(options.store_root);
    for (uint32_t i = 0; i < jobs().size(); ++i) {
      const Job& job = jobs().job(i);
      if (job.state == results::JobState::kDone || job.state == results::JobState::kFailed)
        continue;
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
      const results::Attempt* ran =
          job.state == results::JobState::kRunning ? dispatcher->RestoredAttempt(i) : nullptr;
      Status s = result.ok() ? store->ImportDone(job.id, job.key, *result, ran) : result.status();
      if (!s.ok()) {
        VABS_LOG(Warning) << s.ToString() << "; the job runs again";
        continue;
      }
      dispatcher->Imported(i);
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
        VABS_ASSIGN_OR_RETURN(curve,
                              CurveServerAuth::Start(context, router, options.curve_secret_path,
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
    done_at_start = jobs().counts().done;
    auto next_heartbeat = started;
    auto next_expiry = started + options.heartbeat_interval / 2;
    auto next_tick = started;
    // Group commit: the first change opens a transaction, which is committed (and the replies
    // it covers sent) at most commit_window later, so one commit carries many jobs.
    auto commit_due = Clock::time_point::max();
    while (!dispatcher->Finished()) {
      if (options.stop != nullptr && options.stop->load()) {
        VABS_ASSIGN_OR_RETURN(const bool stopped, Stop(Clock::now()));
        if (stopped) {
          const StateCounts& counts = jobs().counts();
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
      dispatcher->SetWallTime(store->now());
      ++iterations;
      const auto now = Clock::now();
      if (items[0].revents & ZMQ_POLLIN) VABS_RETURN_IF_ERROR(Drain(now));
      drain_s += std::chrono::duration<double>(Clock::now() - now).count();
      if (now >= next_expiry) {
        dispatcher->Expire(now);
        guard.Forget(now);
        VABS_RETURN_IF_ERROR(Carry());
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
      if (!store->InTransaction() || now >= commit_due || dispatcher->Finished()) {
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
        if (!stopping) {
          dispatcher->RebalanceQueuedJobs();
          VABS_RETURN_IF_ERROR(Carry());
        }
        Publish(now);
        next_tick = now + options.tick_interval;
      }
    }
    VABS_RETURN_IF_ERROR(FinishStudy());
    Publish(Clock::now());
    Linger();
    return Status::Ok();
  }

  // options.stop is set: wait up to stop_drain for the workers to hand their jobs back, then
  // stop the jobs still out and commit. True once stopped.
  Result<bool> Stop(Clock::time_point now) {
    if (!stopping) {
      stopping = true;
      stop_deadline = now + options.stop_drain;
      if (dispatcher->HeldLeases() > 0 && options.stop_drain.count() > 0) {
        VABS_LOG(Info) << "stopping: waiting up to " << options.stop_drain.count()
                       << " ms for the workers to hand back " << dispatcher->HeldLeases()
                       << " jobs";
      }
    }
    if (dispatcher->HeldLeases() > 0 && now < stop_deadline) return false;
    dispatcher->StopHeldJobs(now);
    VABS_RETURN_IF_ERROR(Carry());
    VABS_RETURN_IF_ERROR(FlushProgress(now, /*force=*/true));
    VABS_RETURN_IF_ERROR(store->Commit());
    SendOutbox();
    Publish(now);
    return true;
  }

  void ReloadAllowList() {
    if (!curve) {
      VABS_LOG(Warning) << "SIGHUP: no allow-list to reload (CURVE is off)";
      return;
    }
    Status s = curve->ReloadAllowList();
    if (!s.ok()) {
      VABS_LOG(Warning) << "SIGHUP: " << s.ToString() << "; the old list stays";
    }
  }

  Status Drain(Clock::time_point now) {
    std::vector<zmq::message_t> frames;
    for (int n = 0; n < 4096; ++n) {
      frames.clear();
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
      VABS_RETURN_IF_ERROR(
          HandleFrame(identity, peer, frames.size(), frames.back().to_string_view(), now));
    }
    return Status::Ok();
  }

  Status HandleFrame(const std::string& identity, const std::string& peer, size_t frames,
                     std::string_view payload, Clock::time_point now) {
    Admission a = guard.Admit(identity, peer, frames, payload, now);
    if (!a.event.empty()) CountEvent(a.event, a.detail);
    if (a.dropped) {
      // Told so, its leases requeued as lost, its frames ignored for ban_duration.
      Queue(identity, Reject(a.drop_reason));
      dispatcher->DropWorker(identity, now);
    }
    if (!a.reject_reason.empty()) Queue(identity, Reject(a.reject_reason));
    if (!a.accepted) return Carry();
    const proto::Envelope& env = a.message;
    dispatcher->Touch(identity, now);
    switch (env.body_case()) {
      case proto::Envelope::kReady:
        dispatcher->OnReady(identity, env.ready(), now);
        break;
      case proto::Envelope::kHeartbeat:
        dispatcher->OnHeartbeat(identity, env.heartbeat(), now);
        break;
      case proto::Envelope::kProgress:
        dispatcher->OnProgress(identity, env.progress(), now);
        break;
      case proto::Envelope::kResult:
        if (auto to_store = dispatcher->OnResult(identity, env.result(), now)) {
          const Job& job = jobs().job(to_store->job);
          const proto::JobResult& r = env.result().result();
          VABS_RETURN_IF_ERROR(Carry());  // what OnResult decided before the result's rows
          Status stored = store->MarkDone(job.id, job.key, to_store->attempt, r);
          dispatcher->ResultStored(*to_store, r, stored);
        }
        break;
      case proto::Envelope::kRelease:
        dispatcher->OnRelease(identity, env.release(), now);
        break;
      default:
        CountEvent("unexpected_message", BodyName(env));
        break;
    }
    return Carry();
  }

  // Carries out what the dispatcher decided: its rows into the batch transaction (progress
  // into the progress batch), its messages into the outbox (sent after the commit), its
  // refusals into the protocol event counts.
  Status Carry() {
    Actions actions = dispatcher->TakeActions();
    for (const ProtocolEvent& e : actions.events) CountEvent(e.kind, e.detail);
    for (StoreWrite& w : actions.writes) VABS_RETURN_IF_ERROR(Write(w));
    for (Send& s : actions.sends) Queue(s.identity, std::move(s.message));
    return Status::Ok();
  }

  Status Write(StoreWrite& write) {
    if (auto* w = std::get_if<MarkRunningWrite>(&write)) {
      return store->MarkRunning(w->id, w->attempt, w->worker, w->lease_token);
    }
    if (auto* w = std::get_if<MarkStartedWrite>(&write)) {
      return store->MarkStarted(w->id, w->attempt, w->at);
    }
    if (auto* w = std::get_if<EndAttemptWrite>(&write)) {
      return store->EndAttempt(w->id, w->key, w->attempt, w->end, w->error, w->final);
    }
    if (auto* w = std::get_if<MarkBlockedWrite>(&write)) return store->MarkBlocked(w->id, w->error);
    if (auto* w = std::get_if<WorkerWrite>(&write)) {
      return store->UpsertWorker(w->id, w->hostname, w->threads, w->state, w->jobs_done);
    }
    auto& p = std::get<ProgressWrite>(write);
    progress_pending[p.id] = {std::move(p.key), std::move(p.row)};
    return Status::Ok();
  }

  // Writes the progress accepted since the last call: with a batch that is open anyway (no
  // commit of its own), else at most once per heartbeat interval, however many workers report.
  Status FlushProgress(Clock::time_point now, bool force = false) {
    if (progress_pending.empty()) return Status::Ok();
    if (!force && !store->InTransaction() && now < next_progress_flush) return Status::Ok();
    for (const auto& [id, row] : progress_pending) {
      VABS_RETURN_IF_ERROR(store->WriteProgress(id, row.first, row.second));
    }
    progress_pending.clear();
    next_progress_flush = now + options.heartbeat_interval;
    return Status::Ok();
  }

  // Sends the ASSIGN of each job the dispatcher handed out, with its spec from the file.
  Status AssignReadyJobs(Clock::time_point now) {
    const std::vector<Assignment> assigned = dispatcher->AssignReadyJobs(now);
    if (assigned.empty()) return Status::Ok();
    VABS_RETURN_IF_ERROR(Carry());  // the MarkRunning rows
    for (const Assignment& a : assigned) {
      const Job& job = jobs().job(a.job);
      VABS_ASSIGN_OR_RETURN(std::string spec_bytes, store->LoadSpecBytes(job.id));
      proto::Envelope env;
      auto* assign = env.mutable_assign();
      if (!assign->mutable_job()->ParseFromString(spec_bytes)) {
        return Status::Corruption(options.db_path + ": the stored spec of job " + job.key +
                                  " does not parse");
      }
      dispatcher->SetLabels(a.lease_token, assign->job().labels());
      assign->set_lease_token(a.lease_token);
      assign->set_attempt(a.attempt);
      assign->set_store_root(options.store_root);
      Queue(a.identity, std::move(env));
    }
    return Status::Ok();
  }

  // Adaptive seeds: once a variant's evaluations have all ended, maybe more training seeds
  // (adaptive_seeds.h); their jobs join the DAG in this iteration's transaction.
  Status GrowSeeds() {
    if (!adaptive || !adaptive->WantsDecision()) return Status::Ok();
    VABS_RETURN_IF_ERROR(store->Begin());
    VABS_ASSIGN_OR_RETURN(std::vector<proto::JobSpec> added,
                          adaptive->Grow(store->db(), study_id, store->now()));
    if (added.empty()) return Status::Ok();
    VABS_ASSIGN_OR_RETURN(std::vector<results::StoredJob> rows, store->AddJobs(study_id, added));
    const std::vector<JobWork> work = WorkOfPlan(added);
    for (size_t k = 0; k < added.size(); ++k) {
      jobs().AddGrown(added[k], rows[k], EstimateSeconds(work[k]));
    }
    jobs().UpdatePriorities();
    return Status::Ok();
  }

  Status FinishStudy() {
    VABS_RETURN_IF_ERROR(FlushProgress(Clock::now(), /*force=*/true));
    VABS_RETURN_IF_ERROR(store->FinishStudy(study_id));
    dispatcher->SayGoodbye(StudyOverReason());
    VABS_RETURN_IF_ERROR(Carry());
    VABS_RETURN_IF_ERROR(store->Commit());
    SendOutbox();
    const StateCounts& counts = jobs().counts();
    VABS_LOG(Info) << "study " << study.name << " finished: " << counts.done << " done, "
                   << counts.failed << " failed (" << iterations << " loop iterations, " << commits
                   << " commits; " << drain_s << " s in drain, " << commit_s << " s in commit, "
                   << send_s << " s in send)";
    return Status::Ok();
  }

  std::string StudyOverReason() const { return "study " + study.name + " is over"; }

  // After the study: answer every message with "study over" for options.linger, so a worker
  // that connects late exits 0 instead of retrying against a closed port.
  void Linger() {
    if (options.linger.count() <= 0) return;
    const auto until = Clock::now() + options.linger;
    proto::Envelope bye;
    bye.mutable_shutdown()->set_reason(StudyOverReason());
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
        Queue(identity, bye);
        ++told;
      }
      SendOutbox();
    }
    if (told > 0) {
      VABS_LOG(Info) << "told " << told << " late messages that the study is over";
    }
  }

  // ---- bookkeeping -------------------------------------------------------------------------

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
    for (const auto& [identity, w] : dispatcher->workers()) outbox.emplace_back(identity, frame);
  }

  void Queue(const std::string& identity, proto::Envelope env) {
    env.set_protocol_version(kProtocolVersion);  // else EncodeEnvelope encodes a copy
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
    const StateCounts& counts = jobs().counts();
    rate_samples.emplace_back(now, counts.done);
    while (rate_samples.size() > 2 && now - rate_samples.front().first > std::chrono::seconds(5)) {
      rate_samples.pop_front();
    }
    Snapshot s;
    s.study = study.name;
    dispatcher->FillSnapshot(now, &s);
    for (const auto& [kind, n] : events_total) s.protocol_errors += n;
    s.peers_banned = guard.peers_banned();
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
    s.stopping = stopping;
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
  if (study.max_attempts <= 0) study.max_attempts = 3;
  auto impl = std::make_unique<Impl>(std::move(options), std::move(study));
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
  // The high-water mark of this process's own memory (VmHWM). Not getrusage's ru_maxrss:
  // Linux carries that over from the parent through fork and exec, so a coordinator that a
  // 160 MB process spawned would report at least 160 MB whatever it used itself.
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind("VmHWM:", 0) == 0) return std::atof(line.c_str() + 6) / 1024.0;  // kB
  }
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
