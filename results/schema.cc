// Migrations of the study file. Times are ISO-8601 UTC text; durations in seconds.
#include "results/schema.h"

namespace vabs::results {
namespace {

// v1: orchestration state and the result tables of the study.
constexpr char kV1[] = R"sql(
CREATE TABLE schema_version (
  version    INTEGER PRIMARY KEY,
  applied_at TEXT NOT NULL
);

-- One row per study run from this file (normally one).
CREATE TABLE studies (
  id          INTEGER PRIMARY KEY,
  name        TEXT NOT NULL UNIQUE,
  seed        INTEGER NOT NULL,
  spec_text   TEXT NOT NULL,          -- the study spec as text format
  spec_sha256 TEXT NOT NULL,
  created_at  TEXT NOT NULL,
  finished_at TEXT
);

-- One row per job key. state: pending | running | done | failed.
-- id follows plan order, so the coordinator's writes of consecutive jobs share pages.
CREATE TABLE jobs (
  id            INTEGER PRIMARY KEY,
  key           TEXT NOT NULL UNIQUE,
  kind          TEXT NOT NULL,
  kind_version  INTEGER NOT NULL,
  seed          INTEGER NOT NULL,
  spec          BLOB NOT NULL,        -- serialized vabs.proto.JobSpec
  state         TEXT NOT NULL DEFAULT 'pending'
                CHECK (state IN ('pending', 'running', 'done', 'failed')),
  attempts      INTEGER NOT NULL DEFAULT 0,   -- times handed out
  failures      INTEGER NOT NULL DEFAULT 0,   -- attempts that failed (not preemptions)
  preemptions   INTEGER NOT NULL DEFAULT 0,
  worker        TEXT,
  lease_token   TEXT,
  created_at    TEXT NOT NULL,
  started_at    TEXT,
  finished_at   TEXT,
  wall_s        REAL,
  error         TEXT,
  -- Where the job sits in the study grid (JobLabels), for reports.
  stage         TEXT NOT NULL DEFAULT '',
  variant       TEXT NOT NULL DEFAULT '',
  training_seed INTEGER,
  density       TEXT NOT NULL DEFAULT '',
  repetition    INTEGER NOT NULL DEFAULT 0,
  town          TEXT NOT NULL DEFAULT '',
  weather_split TEXT NOT NULL DEFAULT ''
);
-- No index on state: the coordinator keeps states in memory, and an index would cost a
-- page write on every state change.

CREATE TABLE study_jobs (
  study_id INTEGER NOT NULL REFERENCES studies(id),
  job_key  TEXT NOT NULL REFERENCES jobs(key),
  PRIMARY KEY (study_id, job_key)
) WITHOUT ROWID;

-- DAG edges: job_key reads the artifacts of input_key.
CREATE TABLE job_inputs (
  job_key   TEXT NOT NULL REFERENCES jobs(key),
  input_key TEXT NOT NULL REFERENCES jobs(key),
  PRIMARY KEY (job_key, input_key)
) WITHOUT ROWID;
CREATE INDEX job_inputs_input ON job_inputs(input_key);

-- The accepted result of a finished job (exactly one per done key).
-- Keyed by jobs.id (sequential pages); job_key repeats the key for readers.
CREATE TABLE job_results (
  job_id       INTEGER PRIMARY KEY REFERENCES jobs(id),
  job_key      TEXT NOT NULL,
  ok           INTEGER NOT NULL,
  digest       TEXT NOT NULL DEFAULT '',
  applied_seed INTEGER NOT NULL,
  code_version TEXT NOT NULL DEFAULT '',
  attempt      INTEGER NOT NULL,
  worker       TEXT,
  wall_s       REAL,
  result       BLOB NOT NULL          -- serialized vabs.proto.JobResult
);

-- Every attempt of every job, for the record (who ran it, how it ended).
CREATE TABLE job_attempts (
  job_id      INTEGER NOT NULL REFERENCES jobs(id),
  job_key     TEXT NOT NULL,
  attempt     INTEGER NOT NULL,
  worker      TEXT,
  lease_token TEXT NOT NULL,
  started_at  TEXT NOT NULL,
  ended_at    TEXT,
  outcome     TEXT,                   -- done | failed | lost | preempted
  error       TEXT,
  PRIMARY KEY (job_id, attempt)
) WITHOUT ROWID;

CREATE TABLE job_metrics (
  job_key TEXT NOT NULL REFERENCES jobs(key),
  name    TEXT NOT NULL,
  value   REAL NOT NULL,
  PRIMARY KEY (job_key, name)
) WITHOUT ROWID;

CREATE TABLE artifacts (
  job_key TEXT NOT NULL REFERENCES jobs(key),
  path    TEXT NOT NULL,
  sha256  TEXT NOT NULL,
  size    INTEGER NOT NULL,
  PRIMARY KEY (job_key, path)
) WITHOUT ROWID;

-- One row per evaluated episode (docs/design.md).
CREATE TABLE episodes (
  id             INTEGER PRIMARY KEY,
  job_key        TEXT NOT NULL REFERENCES jobs(key),
  variant        TEXT NOT NULL,
  training_seed  INTEGER NOT NULL,
  town           TEXT NOT NULL,
  weather_split  TEXT NOT NULL,       -- train | test
  weather        INTEGER NOT NULL,
  density        TEXT NOT NULL,       -- empty | regular | dense
  repetition     INTEGER NOT NULL DEFAULT 0,
  route          INTEGER NOT NULL,
  outcome        TEXT NOT NULL CHECK (outcome IN ('success', 'collision_vehicle',
                   'collision_pedestrian', 'collision_static', 'timeout')),
  steps          INTEGER NOT NULL,
  distance_m     REAL NOT NULL,
  route_length_m REAL NOT NULL,
  red_lights     INTEGER NOT NULL DEFAULT 0,
  seed           INTEGER NOT NULL,
  state_hash     TEXT NOT NULL DEFAULT '',
  UNIQUE (job_key, route, weather)
);
CREATE INDEX episodes_cell ON episodes(variant, training_seed, town, weather_split, density);

CREATE TABLE training_curves (
  job_key       TEXT NOT NULL REFERENCES jobs(key),
  variant       TEXT NOT NULL,
  training_seed INTEGER NOT NULL,
  step          INTEGER NOT NULL,
  loss          REAL NOT NULL,
  val_loss      REAL,
  learning_rate REAL,
  PRIMARY KEY (job_key, step)
);

CREATE TABLE perception_metrics (
  job_key       TEXT NOT NULL REFERENCES jobs(key),
  variant       TEXT NOT NULL,
  training_seed INTEGER NOT NULL,
  name          TEXT NOT NULL,        -- miou, iou/road, ap/vehicle, ...
  value         REAL NOT NULL,
  PRIMARY KEY (job_key, name)
);

-- Paper Table I: annotation cost of each variant of the study.
CREATE TABLE annotation_cost (
  study_id         INTEGER NOT NULL REFERENCES studies(id),
  variant          TEXT NOT NULL,
  kind             TEXT NOT NULL,     -- rgb | privileged | standard | hybrid
  classes          INTEGER NOT NULL,
  images           INTEGER NOT NULL,
  seconds_per_unit REAL NOT NULL,     -- per image per class
  hours            REAL NOT NULL,
  PRIMARY KEY (study_id, variant)
);

-- The coordinator's view of its workers.
CREATE TABLE workers (
  id         TEXT PRIMARY KEY,
  hostname   TEXT,
  threads    INTEGER,
  first_seen TEXT NOT NULL,
  last_seen  TEXT NOT NULL,
  state      TEXT NOT NULL,           -- idle | busy | lost | gone
  jobs_done  INTEGER NOT NULL DEFAULT 0
);

-- Counters of refused input on the coordinator socket (garbage, bad version, ...).
CREATE TABLE protocol_events (
  kind  TEXT PRIMARY KEY,
  count INTEGER NOT NULL
);

-- One coordinator at a time holds the file: an flock on <db>.lock (results/state_store.h).
)sql";

// v2: the reference tables of the statistics views (results/views.h fills t_quantiles
// and creates the views over them).
constexpr char kV2[] = R"sql(
-- Two-sided 95 % Student t quantiles t(0.975, df); a df between rows uses the row below it
-- (a slightly wider, conservative interval). Its rows: results::StudentT975Table().
CREATE TABLE t_quantiles (df INTEGER PRIMARY KEY, t975 REAL NOT NULL);

-- NoCrash densities in the paper's order, with the letters of its tables (O = overall).
CREATE TABLE densities (name TEXT PRIMARY KEY, ord INTEGER NOT NULL, letter TEXT NOT NULL);
INSERT INTO densities(name, ord, letter) VALUES
  ('empty', 1, 'E'), ('regular', 2, 'R'), ('dense', 3, 'D'), ('overall', 4, 'O');
)sql";

// v3: whether the ego stood still when it was hit (sim: CollisionEvent::ego_standing), so
// that a report can show collisions that traffic caused apart.
constexpr char kV3[] = R"sql(
ALTER TABLE episodes ADD COLUMN hit_while_stopped INTEGER NOT NULL DEFAULT 0;
)sql";

// v4: adaptive training seeds: each seed the coordinator added to a variant,
// and why (the widest 95 % interval of its success rate against the study's target).
constexpr char kV4[] = R"sql(
CREATE TABLE seed_decisions (
  study_id       INTEGER NOT NULL REFERENCES studies(id),
  variant        TEXT NOT NULL,
  training_seed  INTEGER NOT NULL,     -- the seed added
  ci95           REAL,                 -- half-width (points) of the widest cell; NULL: < 2 seeds
  target         REAL NOT NULL,        -- seeds.ci95_below
  town           TEXT NOT NULL,        -- the widest cell
  weather_split  TEXT NOT NULL,
  density        TEXT NOT NULL,
  seeds_finished INTEGER NOT NULL,     -- finished training seeds of the variant at the time
  decided_at     TEXT NOT NULL,
  message        TEXT NOT NULL,        -- "added seed 4 to hybrid: CI 12.3 > 5.0 (...)"
  PRIMARY KEY (study_id, variant, training_seed)
);
)sql";

// v5: seed_stats gained a row for every planned cell (a view: results/views.cc).
constexpr char kV5[] = R"sql(
)sql";

// v6: the latest progress of each job's latest attempt, as the coordinator
// last committed it; `vabs status` and the dashboard show it for the running jobs.
constexpr char kV6[] = R"sql(
CREATE TABLE job_progress (
  job_id        INTEGER PRIMARY KEY REFERENCES jobs(id),
  job_key       TEXT NOT NULL,
  attempt       INTEGER NOT NULL,     -- the attempt it belongs to (jobs.attempts while running)
  worker        TEXT,
  step          INTEGER NOT NULL,
  total_steps   INTEGER NOT NULL,
  loss          REAL,                 -- 0: the kind reports no loss
  samples_per_s REAL,                 -- 0: the kind measures no throughput
  eta_s         REAL,
  updated_at    TEXT NOT NULL
);
)sql";

// v7: the work of every attempt, so that a job's compute time is that of all its
// attempts; and when an attempt began to run on its worker (NULL while it waits there,
// prefetched behind the worker's running job).
constexpr char kV7[] = R"sql(
ALTER TABLE job_attempts ADD COLUMN run_started_at TEXT;
ALTER TABLE job_attempts ADD COLUMN wall_s REAL;
ALTER TABLE jobs ADD COLUMN run_started_at TEXT;
)sql";

}  // namespace

const std::vector<std::string>& Migrations() {
  static const std::vector<std::string> kMigrations = {kV1, kV2, kV3, kV4, kV5, kV6, kV7};
  return kMigrations;
}

}  // namespace vabs::results
