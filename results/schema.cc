// Migrations of the study file. Times are ISO-8601 UTC text; durations in seconds.
#include "results/schema.h"

namespace vabs::results {

const std::vector<std::string>& Migrations() {
  static const std::vector<std::string> kMigrations = {
      // v1: orchestration state and the result tables of the study.
      R"sql(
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
CREATE TABLE jobs (
  key           TEXT PRIMARY KEY,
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
CREATE INDEX jobs_state ON jobs(state);

CREATE TABLE study_jobs (
  study_id INTEGER NOT NULL REFERENCES studies(id),
  job_key  TEXT NOT NULL REFERENCES jobs(key),
  PRIMARY KEY (study_id, job_key)
);

-- DAG edges: job_key reads the artifacts of input_key.
CREATE TABLE job_inputs (
  job_key   TEXT NOT NULL REFERENCES jobs(key),
  input_key TEXT NOT NULL REFERENCES jobs(key),
  PRIMARY KEY (job_key, input_key)
);
CREATE INDEX job_inputs_input ON job_inputs(input_key);

-- The accepted result of a finished job (exactly one per done key).
CREATE TABLE job_results (
  job_key      TEXT PRIMARY KEY REFERENCES jobs(key),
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
  job_key     TEXT NOT NULL REFERENCES jobs(key),
  attempt     INTEGER NOT NULL,
  worker      TEXT,
  lease_token TEXT NOT NULL,
  started_at  TEXT NOT NULL,
  ended_at    TEXT,
  outcome     TEXT,                   -- done | failed | lost | preempted
  error       TEXT,
  PRIMARY KEY (job_key, attempt)
);

CREATE TABLE job_metrics (
  job_key TEXT NOT NULL REFERENCES jobs(key),
  name    TEXT NOT NULL,
  value   REAL NOT NULL,
  PRIMARY KEY (job_key, name)
);

CREATE TABLE artifacts (
  job_key TEXT NOT NULL REFERENCES jobs(key),
  path    TEXT NOT NULL,
  sha256  TEXT NOT NULL,
  size    INTEGER NOT NULL,
  PRIMARY KEY (job_key, path)
);

-- One row per evaluated episode (DESIGN §6).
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

-- Who holds the file: one coordinator at a time.
CREATE TABLE coordinator_lock (
  id         INTEGER PRIMARY KEY CHECK (id = 1),
  pid        INTEGER NOT NULL,
  hostname   TEXT NOT NULL,
  started_at TEXT NOT NULL
);
)sql",
  };
  return kMigrations;
}

}  // namespace vabs::results
