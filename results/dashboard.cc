// The dashboard's HTTP server. Every request opens its own read-only connection, so the
// coordinator keeps writing while pages are served (WAL readers never block the writer).
#include "results/dashboard.h"

#include <httplib.h>

#include <chrono>
#include <mutex>
#include <thread>

#include "results/progress.h"
#include "results/report.h"
#include "shared/log.h"

namespace vabs::results {
namespace {

using nlohmann::json;

// The page: polls /api/status and /api/fragment and swaps them in. No external resources.
const char* kDashboardPage = R"html(<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>vabs dashboard</title>
<link rel="icon" href="data:,">
<style>@REPORT_CSS@
#progress { display: flex; gap: 1.5em; flex-wrap: wrap; padding: 0.6em 1em; background: #f6f8fa;
            border: 1px solid #ddd; border-radius: 6px; }
#progress div b { display: block; font-size: 20px; }
#bar { display: flex; height: 8px; background: #e0e0e0; border-radius: 4px; margin: 0.6em 0 1em;
       overflow: hidden; }
#bar div { height: 8px; width: 0; }
#bar-done { background: #2e7d32; }
#bar-failed { background: #c62828; }
#updated { font-size: 12px; color: #777; }
.pbar { display: inline-block; width: 8em; height: 8px; background: #e0e0e0; border-radius: 4px;
        vertical-align: middle; margin-right: 0.5em; overflow: hidden; }
.pbar div { height: 8px; background: #1565c0; }
</style></head><body>
<h1 id="title">vabs dashboard</h1>
<div id="progress"></div>
<div id="bar"><div id="bar-done" title="done"></div><div id="bar-failed" title="failed"></div></div>
<div id="updated">loading...</div>
<div id="running"></div>
<div id="report"></div>
<script>
"use strict";
const POLL_MS = __POLL_MS__;
function fmtSeconds(s) {
  if (s === null || s === undefined || !isFinite(s)) return "-";
  s = Math.round(s);
  if (s < 60) return s + " s";
  if (s < 3600) return Math.floor(s / 60) + " min " + (s % 60) + " s";
  return Math.floor(s / 3600) + " h " + Math.floor((s % 3600) / 60) + " min";
}
function stat(label, value, id) {
  const d = document.createElement("div");
  d.id = id;
  const b = document.createElement("b");
  b.textContent = value;
  d.appendChild(b);
  d.appendChild(document.createTextNode(label));
  return d;
}
function showStatus(s) {
  const p = document.getElementById("progress");
  p.replaceChildren();
  const jobs = s.jobs || {};
  for (const state of ["pending", "running", "done", "failed"]) {
    p.appendChild(stat(state, jobs[state] || 0, "jobs-" + state));
  }
  p.appendChild(stat("workers alive", s.workers_alive ?? "-", "workers"));
  const rate = s.jobs_per_s;
  p.appendChild(stat("jobs / s", rate === null || rate === undefined ? "-" : rate.toFixed(2), "rate"));
  p.appendChild(stat(s.finished ? "finished" : "ETA", s.finished ? "done" : fmtSeconds(s.eta_s), "eta"));
  const total = s.total ?? jobs.total ?? 0;
  const stages = s.stages || {};
  for (const [name, c] of Object.entries(stages)) {
    const all = (c.pending || 0) + (c.running || 0) + (c.done || 0) + (c.failed || 0);
    p.appendChild(stat(name, (c.done || 0) + "/" + all, "stage-" + name));
  }
  // Done in green, failed in red: a study with many failures must not look healthy.
  const share = n => (total ? 100 * (n || 0) / total : 0).toFixed(1) + "%";
  document.getElementById("bar-done").style.width = share(jobs.done);
  document.getElementById("bar-failed").style.width = share(jobs.failed);
  if (s.study) document.getElementById("title").textContent = "vabs: " + s.study;
}
// Running jobs: step / total as a bar, loss, samples/s, ETA (from the coordinator's PROGRESS).
function showRunning(running) {
  const box = document.getElementById("running");
  box.replaceChildren();
  if (!running || running.length === 0) return;
  const h = document.createElement("h2");
  h.textContent = "Running jobs (" + running.length + ")";
  box.appendChild(h);
  const table = document.createElement("table");
  table.id = "running-table";
  table.className = "vabs";
  const head = table.createTHead().insertRow();
  for (const title of ["job", "worker", "progress", "loss", "samples / s", "ETA", "updated"]) {
    const th = document.createElement("th");
    th.textContent = title;
    head.appendChild(th);
  }
  const body = table.createTBody();
  const num = v => typeof v === "number" && isFinite(v);
  for (const r of running) {
    const row = body.insertRow();
    row.dataset.key = r.key;
    let label = r.stage || r.key.slice(0, 12);
    if (r.variant) label += " " + r.variant;
    if (num(r.training_seed)) label += " s" + r.training_seed;
    row.insertCell().textContent = label;
    row.insertCell().textContent = r.worker || "-";
    const cell = row.insertCell();
    cell.className = "progress";
    if (num(r.step) && num(r.total_steps)) {
      const pct = r.total_steps > 0 ? 100 * r.step / r.total_steps : 0;
      const bar = document.createElement("span");
      bar.className = "pbar";
      const fill = document.createElement("div");
      fill.style.width = pct.toFixed(1) + "%";
      bar.appendChild(fill);
      cell.appendChild(bar);
      cell.appendChild(document.createTextNode(r.step + "/" + r.total_steps + " (" + pct.toFixed(0) + "%)"));
    } else {
      cell.textContent = r.started === false ? "queued on its worker" : "no progress yet";
    }
    const figure = text => {
      const c = row.insertCell();
      c.className = "num";
      c.textContent = text;
    };
    figure(num(r.loss) && r.loss !== 0 ? r.loss.toPrecision(3) : "-");
    figure(num(r.samples_per_s) && r.samples_per_s > 0 ? r.samples_per_s.toFixed(0) : "-");
    figure(num(r.eta_s) && r.eta_s > 0 ? fmtSeconds(r.eta_s) : "-");
    figure(num(r.age_s) ? fmtSeconds(r.age_s) + " ago" : "-");
  }
  box.appendChild(table);
}
async function poll() {
  try {
    const [status, fragment] = await Promise.all([
      fetch("/api/status", {cache: "no-store"}).then(r => r.json()),
      fetch("/api/fragment", {cache: "no-store"}).then(r => r.text())]);
    showStatus(status);
    showRunning(status.running);
    document.getElementById("report").innerHTML = fragment;
    document.getElementById("updated").textContent = "updated " + new Date().toLocaleTimeString();
    document.body.dataset.loaded = "true";
  } catch (e) {
    document.getElementById("updated").textContent = "cannot reach the coordinator: " + e;
  }
  setTimeout(poll, POLL_MS);
}
poll();
</script></body></html>
)html";

std::string PageHtml(int poll_ms) {
  std::string page = kDashboardPage;
  const std::string marker = "__POLL_MS__";
  page.replace(page.find(marker), marker.size(), std::to_string(poll_ms));
  const std::string css = "@REPORT_CSS@";
  page.replace(page.find(css), css.size(), ReportCss());
  return page;
}

json TableJson(const Table& t) {
  return {{"id", t.id},     {"title", t.title},     {"headers", t.headers},
          {"rows", t.rows}, {"records", t.records}, {"note", t.note}};
}

void SendError(httplib::Response& res, const Status& status) {
  res.status = status.code() == StatusCode::kNotFound ? 404 : 500;
  res.set_content(json{{"error", status.ToString()}}.dump(), "application/json");
}

// What the report depends on, cheaply: a poll on an unchanged study reuses the last report
// instead of re-running the statistics views (about 1 s for 50k episodes on one core).
Result<std::string> ResultsFingerprint(Db& db) {
  VABS_ASSIGN_OR_RETURN(
      Statement st,
      db.Prepare("SELECT (SELECT coalesce(max(id), 0) || '/' || count(*) FROM episodes),"
                 " (SELECT count(*) FROM training_curves), (SELECT count(*) FROM annotation_cost),"
                 " (SELECT count(*) || '/' || total(state = 'failed') FROM jobs"
                 "  WHERE stage = 'evaluate'), (SELECT count(*) FROM studies)"));
  VABS_ASSIGN_OR_RETURN(bool row, st.Step());
  VABS_CHECK(row);
  std::string key;
  for (int c = 0; c < st.ColumnCount(); ++c) key += st.ColumnText(c) + ";";
  return key;
}

}  // namespace

struct DashboardServer::Impl {
  httplib::Server server;
  std::thread thread;
  std::mutex join_mu;

  // The last report built, by results fingerprint (guarded by cache_mu).
  std::mutex cache_mu;
  std::string cache_key;
  std::string cached_fragment;
  std::string cached_tables;

  // Returns the fragment and the tables JSON of the study at `path`, rebuilt only when its
  // results changed. Thread safe.
  Status Cached(const std::string& path, std::string* fragment, std::string* tables) {
    VABS_ASSIGN_OR_RETURN(std::unique_ptr<Db> db, OpenStudyForReading(path));
    VABS_ASSIGN_OR_RETURN(std::string key, ResultsFingerprint(*db));
    {
      std::lock_guard<std::mutex> lock(cache_mu);
      if (key == cache_key) {
        *fragment = cached_fragment;
        *tables = cached_tables;
        return Status::Ok();
      }
    }
    VABS_ASSIGN_OR_RETURN(Report report, BuildReport(*db));
    const json report_json = ReportJson(report);
    *fragment = RenderHtmlFragment(report);
    *tables = report_json.dump();
    std::lock_guard<std::mutex> lock(cache_mu);
    cache_key = key;
    cached_fragment = *fragment;
    cached_tables = *tables;
    return Status::Ok();
  }
};

DashboardServer::DashboardServer(std::string db_path, DashboardOptions options)
    : impl_(std::make_unique<Impl>()), db_path_(std::move(db_path)), options_(std::move(options)) {}

DashboardServer::~DashboardServer() { Stop(); }

std::string DashboardServer::url() const {
  return "http://" + options_.host + ":" + std::to_string(port_) + "/";
}

bool IsLoopbackHost(const std::string& host) {
  return host.rfind("127.", 0) == 0 || host == "localhost" || host == "::1" || host == "[::1]";
}

Result<int> DashboardServer::Start() {
  auto& server = impl_->server;
  const std::string path = db_path_;
  const std::string page = PageHtml(options_.poll_ms);
  server.Get("/", [page](const httplib::Request&, httplib::Response& res) {
    res.set_header("Cache-Control", "no-store");
    res.set_content(page, "text/html; charset=utf-8");
  });
  auto live = options_.live_status;
  server.Get("/api/status", [path, live](const httplib::Request&, httplib::Response& res) {
    res.set_header("Cache-Control", "no-store");
    if (live) {
      res.set_content(live(), "application/json");
      return;
    }
    auto db = OpenStudyForReading(path);
    if (!db.ok()) return SendError(res, db.status());
    auto status = StudyStatusFromDb(**db);
    if (!status.ok()) return SendError(res, status.status());
    res.set_content(status->dump(), "application/json");
  });
  Impl* impl = impl_.get();
  server.Get("/api/tables", [path, impl](const httplib::Request&, httplib::Response& res) {
    res.set_header("Cache-Control", "no-store");
    std::string fragment, tables;
    if (Status s = impl->Cached(path, &fragment, &tables); !s.ok()) return SendError(res, s);
    res.set_content(tables, "application/json");
  });
  server.Get("/api/fragment", [path, impl](const httplib::Request&, httplib::Response& res) {
    res.set_header("Cache-Control", "no-store");
    std::string fragment, tables;
    if (Status s = impl->Cached(path, &fragment, &tables); !s.ok()) return SendError(res, s);
    res.set_content(fragment, "text/html; charset=utf-8");
  });

  // SO_REUSEADDR only: httplib's default adds SO_REUSEPORT, which would let a second
  // dashboard share a busy port silently instead of failing.
  server.set_socket_options([](socket_t sock) {
    int yes = 1;
    setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
  });
  if (options_.port == 0) {
    port_ = server.bind_to_any_port(options_.host.c_str());
  } else {
    port_ = server.bind_to_port(options_.host.c_str(), options_.port) ? options_.port : -1;
  }
  if (port_ <= 0) {
    return Status::Unavailable("dashboard: cannot listen on " + options_.host + ":" +
                               std::to_string(options_.port) +
                               " (in use, or not an address of this host); pick another "
                               "--http HOST:PORT");
  }
  if (!IsLoopbackHost(options_.host)) {
    VABS_LOG(Warning) << "dashboard: serving the study on " << options_.host << ":" << port_
                      << ", reachable from the network without authentication; bind "
                         "127.0.0.1 (and use an SSH tunnel) unless this network is trusted";
  }
  impl_->thread = std::thread([this] { impl_->server.listen_after_bind(); });
  // stop() is a no-op until the loop runs, so a Stop() right after Start() would hang the
  // join: wait for the loop (it starts within microseconds; the bound socket already queues
  // connections).
  for (int i = 0; i < 5000 && !server.is_running(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return port_;
}

void DashboardServer::Stop() {
  impl_->server.stop();
  std::lock_guard<std::mutex> lock(impl_->join_mu);
  if (impl_->thread.joinable()) impl_->thread.join();
}

void DashboardServer::Wait() {
  std::lock_guard<std::mutex> lock(impl_->join_mu);
  if (impl_->thread.joinable()) impl_->thread.join();
}

Result<json> StudyStatusFromDb(Db& db) {
  json status = {{"source", "db"}};
  json jobs = {{"pending", 0}, {"running", 0}, {"done", 0}, {"failed", 0}};
  int64_t total = 0;
  {
    VABS_ASSIGN_OR_RETURN(Statement st,
                          db.Prepare("SELECT state, count(*) FROM jobs GROUP BY state"));
    while (true) {
      VABS_ASSIGN_OR_RETURN(bool row, st.Step());
      if (!row) break;
      jobs[st.ColumnText(0)] = st.ColumnInt(1);
      total += st.ColumnInt(1);
    }
  }
  status["jobs"] = jobs;
  status["total"] = total;
  VABS_ASSIGN_OR_RETURN(
      int64_t alive, db.QueryInt("SELECT count(*) FROM workers WHERE state IN ('idle', 'busy')"));
  status["workers_alive"] = alive;
  // Throughput over the span of finished jobs; the ETA assumes it holds for the rest.
  VABS_ASSIGN_OR_RETURN(
      Statement span,
      db.Prepare("SELECT count(*), (julianday(max(finished_at)) - julianday(min(started_at)))"
                 " * 86400.0 FROM jobs WHERE state IN ('done', 'failed')"
                 " AND started_at IS NOT NULL AND finished_at IS NOT NULL"));
  VABS_ASSIGN_OR_RETURN(bool has_row, span.Step());
  const int64_t finished = jobs["done"].get<int64_t>() + jobs["failed"].get<int64_t>();
  status["jobs_per_s"] = nullptr;
  status["eta_s"] = nullptr;
  if (has_row && span.ColumnInt(0) > 0 && !span.ColumnIsNull(1) && span.ColumnDouble(1) > 0) {
    const double rate = span.ColumnInt(0) / span.ColumnDouble(1);
    status["jobs_per_s"] = rate;
    status["eta_s"] = static_cast<double>(total - finished) / rate;
  }
  VABS_ASSIGN_OR_RETURN(Statement study,
                        db.Prepare("SELECT name, finished_at IS NOT NULL FROM studies "
                                   "ORDER BY id DESC LIMIT 1"));
  VABS_ASSIGN_OR_RETURN(bool has_study, study.Step());
  status["study"] = has_study ? study.ColumnText(0) : "";
  status["finished"] = (has_study && study.ColumnInt(1) != 0) || (total > 0 && finished == total);
  VABS_ASSIGN_OR_RETURN(status["running"], ReadRunningJobs(db));
  return status;
}

Result<json> ReportJson(Db& db) {
  VABS_ASSIGN_OR_RETURN(Report report, BuildReport(db));
  return ReportJson(report);
}

json ReportJson(const Report& report) {
  json out = {{"study", report.study},
              {"tables", json::array()},
              {"bars", json::array()},
              {"curves", json::array()}};
  for (const auto& t : report.tables) out["tables"].push_back(TableJson(t));
  for (const auto& b : report.bars) {
    out["bars"].push_back({{"variant", b.variant},
                           {"town", b.town},
                           {"weather_split", b.weather_split},
                           {"density", b.density},
                           {"success", b.success},
                           {"collision", b.collision},
                           {"timeout", b.timeout},
                           {"seeds", b.seeds}});
  }
  for (const auto& c : report.curves) {
    out["curves"].push_back(
        {{"variant", c.variant}, {"training_seed", c.training_seed}, {"stage", c.stage},
         {"points", c.points}});
  }
  return out;
}

}  // namespace vabs::results
