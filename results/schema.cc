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

-- One coordinator at a time holds the file: an flock on <db>.lock (coordinator/state_store.h).
)sql",
      // v2: statistics views (docs/design.md). Plain SQL plus sqrt(), so the sqlite3 shell can query
      // them too; rates are percentages; std is the sample std (n - 1). docs/schema.md.
      R"sql(
-- Two-sided 95 % Student t quantiles t(0.975, df); a df between rows uses the row below it
-- (a slightly wider, conservative interval).
CREATE TABLE t_quantiles (df INTEGER PRIMARY KEY, t975 REAL NOT NULL);
INSERT INTO t_quantiles(df, t975) VALUES
  (1, 12.7062), (2, 4.3027), (3, 3.1824), (4, 2.7764), (5, 2.5706), (6, 2.4469), (7, 2.3646),
  (8, 2.3060), (9, 2.2622), (10, 2.2281), (11, 2.2010), (12, 2.1788), (13, 2.1604),
  (14, 2.1448), (15, 2.1314), (16, 2.1199), (17, 2.1098), (18, 2.1009), (19, 2.0930),
  (20, 2.0860), (25, 2.0595), (30, 2.0423), (40, 2.0211), (60, 2.0003), (120, 1.9799),
  (1000000, 1.9600);

-- NoCrash densities in the paper's order, with the letters of its tables (O = overall).
CREATE TABLE densities (name TEXT PRIMARY KEY, ord INTEGER NOT NULL, letter TEXT NOT NULL);
INSERT INTO densities(name, ord, letter) VALUES
  ('empty', 1, 'E'), ('regular', 2, 'R'), ('dense', 3, 'D'), ('overall', 4, 'O');

-- One evaluation run: one model, one condition, one repetition.
CREATE VIEW run_rates AS
SELECT variant, training_seed, town, weather_split, lower(density) AS density, repetition,
       count(*) AS episodes,
       100.0 * sum(outcome = 'success') / count(*) AS success,
       100.0 * sum(outcome LIKE 'collision%') / count(*) AS collision,
       100.0 * sum(outcome = 'collision_vehicle') / count(*) AS collision_vehicle,
       100.0 * sum(outcome = 'collision_pedestrian') / count(*) AS collision_pedestrian,
       100.0 * sum(outcome = 'collision_static') / count(*) AS collision_static,
       100.0 * sum(outcome = 'timeout') / count(*) AS timeout
FROM episodes
GROUP BY variant, training_seed, town, weather_split, lower(density), repetition;

-- One trained model in one condition: the mean over its evaluation repetitions.
CREATE VIEW seed_rates AS
SELECT variant, training_seed, town, weather_split, density,
       count(*) AS repetitions, sum(episodes) AS episodes,
       avg(success) AS success, avg(collision) AS collision,
       avg(collision_vehicle) AS collision_vehicle,
       avg(collision_pedestrian) AS collision_pedestrian,
       avg(collision_static) AS collision_static, avg(timeout) AS timeout
FROM run_rates
GROUP BY variant, training_seed, town, weather_split, density;

-- Every (model, condition) the study planned: its evaluate jobs in any state, plus any cell
-- that has episodes. state is the job's ('done' for episodes), and 'failed' also when a job
-- upstream of it failed (its training, say), since such a job will never run.
CREATE VIEW planned_cells AS
WITH RECURSIVE blocked(key) AS (
  SELECT key FROM jobs WHERE state = 'failed'
  UNION
  SELECT i.job_key FROM job_inputs i JOIN blocked b ON i.input_key = b.key)
SELECT variant, training_seed, town, weather_split, lower(density) AS density,
       CASE WHEN key IN (SELECT key FROM blocked) THEN 'failed' ELSE state END AS state
FROM jobs WHERE stage = 'evaluate' AND training_seed IS NOT NULL
UNION
SELECT DISTINCT variant, training_seed, town, weather_split, lower(density), 'done'
FROM episodes;

-- The paper's "O": per model, the mean of its densities. A model that lacks a density the
-- study evaluates (for that variant, town and split) has no overall row rather than a
-- biased one.
CREATE VIEW seed_rates_overall AS
WITH planned AS (
  SELECT variant, town, weather_split, count(DISTINCT density) AS densities
  FROM planned_cells GROUP BY variant, town, weather_split),
per_model AS (
  SELECT variant, training_seed, town, weather_split, count(*) AS densities,
         sum(repetitions) AS repetitions, sum(episodes) AS episodes,
         avg(success) AS success, avg(collision) AS collision,
         avg(collision_vehicle) AS collision_vehicle,
         avg(collision_pedestrian) AS collision_pedestrian,
         avg(collision_static) AS collision_static, avg(timeout) AS timeout
  FROM seed_rates GROUP BY variant, training_seed, town, weather_split)
SELECT m.variant, m.training_seed, m.town, m.weather_split, 'overall' AS density,
       m.repetitions, m.episodes, m.success, m.collision, m.collision_vehicle,
       m.collision_pedestrian, m.collision_static, m.timeout
FROM per_model m
JOIN planned p ON p.variant = m.variant AND p.town = m.town
  AND p.weather_split = m.weather_split
WHERE m.densities = p.densities;

CREATE VIEW seed_rates_all AS
SELECT * FROM seed_rates UNION ALL SELECT * FROM seed_rates_overall;

-- Planned / finished / failed training seeds per cell (overall: over all densities), so a
-- table with a missing seed says so instead of quietly reporting a smaller std.
CREATE VIEW seed_counts AS
WITH cells AS (
  SELECT variant, training_seed, town, weather_split, density, state FROM planned_cells
  UNION ALL
  SELECT variant, training_seed, town, weather_split, 'overall', state FROM planned_cells),
finished AS (
  SELECT variant, town, weather_split, density, count(*) AS n
  FROM seed_rates_all GROUP BY variant, town, weather_split, density)
SELECT c.variant, c.town, c.weather_split, c.density,
       count(DISTINCT c.training_seed) AS planned_seeds,
       coalesce(max(f.n), 0) AS finished_seeds,
       count(DISTINCT CASE WHEN c.state = 'failed' THEN c.training_seed END) AS failed_seeds
FROM cells c
LEFT JOIN finished f ON f.variant = c.variant AND f.town = c.town
  AND f.weather_split = c.weather_split AND f.density = c.density
GROUP BY c.variant, c.town, c.weather_split, c.density;

-- Paper Table II: across training seeds, per (variant, town, weather split, density).
-- std = sqrt((sum x^2 - (sum x)^2 / n) / (n - 1)); cv = std / mean; ci95 is the half-width
-- of the 95 % t interval of the mean. NULL where undefined (n < 2, mean 0).
CREATE VIEW seed_stats AS
WITH sums AS (
  SELECT variant, town, weather_split, density, count(*) AS n,
         sum(success) AS s1, sum(success * success) AS s2,
         min(success) AS min_success, max(success) AS max_success,
         sum(collision) AS c1, sum(collision * collision) AS c2,
         sum(timeout) AS o1, sum(timeout * timeout) AS o2,
         avg(collision_vehicle) AS collision_vehicle,
         avg(collision_pedestrian) AS collision_pedestrian,
         avg(collision_static) AS collision_static
  FROM seed_rates_all GROUP BY variant, town, weather_split, density),
moments AS (
  SELECT *, s1 / n AS mean,
         CASE WHEN n > 1 THEN sqrt(max(0.0, (s2 - s1 * s1 / n) / (n - 1))) END AS std,
         c1 / n AS collision,
         CASE WHEN n > 1 THEN sqrt(max(0.0, (c2 - c1 * c1 / n) / (n - 1))) END AS collision_std,
         o1 / n AS timeout,
         CASE WHEN n > 1 THEN sqrt(max(0.0, (o2 - o1 * o1 / n) / (n - 1))) END AS timeout_std
  FROM sums)
SELECT m.variant, m.town, m.weather_split, m.density, m.n AS seeds,
       k.planned_seeds, k.failed_seeds,
       m.mean, m.std, CASE WHEN m.mean > 0 THEN m.std / m.mean END AS cv,
       (SELECT t.t975 FROM t_quantiles t WHERE t.df <= m.n - 1 ORDER BY t.df DESC LIMIT 1)
         * m.std / sqrt(m.n) AS ci95,
       m.min_success, m.max_success,
       m.collision, m.collision_std, m.timeout, m.timeout_std,
       m.collision_vehicle, m.collision_pedestrian, m.collision_static
FROM moments m
LEFT JOIN seed_counts k ON k.variant = m.variant AND k.town = m.town
  AND k.weather_split = m.weather_split AND k.density = m.density;

-- Paper Table III: the spread over evaluation repetitions of one model, kept apart from the
-- spread over training seeds.
CREATE VIEW repetition_stats AS
WITH sums AS (
  SELECT variant, training_seed, town, weather_split, density, count(*) AS n,
         sum(success) AS s1, sum(success * success) AS s2
  FROM run_rates GROUP BY variant, training_seed, town, weather_split, density)
SELECT variant, training_seed, town, weather_split, density, n AS repetitions,
       s1 / n AS mean,
       CASE WHEN n > 1 THEN sqrt(max(0.0, (s2 - s1 * s1 / n) / (n - 1))) END AS std
FROM sums;
)sql",
      // v3: whether the ego stood still when it was hit (sim: CollisionEvent::ego_standing), so
      // that a report can show collisions that traffic caused apart.
      R"sql(
ALTER TABLE episodes ADD COLUMN hit_while_stopped INTEGER NOT NULL DEFAULT 0;
)sql",
      // v4: adaptive training seeds: each seed the coordinator added to a variant,
      // and why (the widest 95 % interval of its success rate against the study's target).
      R"sql(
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
)sql",
      // v5: seed_stats has a row for every planned cell, also one with no finished seed yet
      // (seeds = 0, statistics NULL), so the shell shows "0/3 seeds" where vabs report does.
      R"sql(
DROP VIEW seed_stats;
CREATE VIEW seed_stats AS
WITH sums AS (
  SELECT variant, town, weather_split, density, count(*) AS n,
         sum(success) AS s1, sum(success * success) AS s2,
         min(success) AS min_success, max(success) AS max_success,
         sum(collision) AS c1, sum(collision * collision) AS c2,
         sum(timeout) AS o1, sum(timeout * timeout) AS o2,
         avg(collision_vehicle) AS collision_vehicle,
         avg(collision_pedestrian) AS collision_pedestrian,
         avg(collision_static) AS collision_static
  FROM seed_rates_all GROUP BY variant, town, weather_split, density),
moments AS (
  SELECT *, s1 / n AS mean,
         CASE WHEN n > 1 THEN sqrt(max(0.0, (s2 - s1 * s1 / n) / (n - 1))) END AS std,
         c1 / n AS collision,
         CASE WHEN n > 1 THEN sqrt(max(0.0, (c2 - c1 * c1 / n) / (n - 1))) END AS collision_std,
         o1 / n AS timeout,
         CASE WHEN n > 1 THEN sqrt(max(0.0, (o2 - o1 * o1 / n) / (n - 1))) END AS timeout_std
  FROM sums),
cells AS (
  SELECT variant, town, weather_split, density FROM seed_counts
  UNION
  SELECT variant, town, weather_split, density FROM sums)
SELECT c.variant, c.town, c.weather_split, c.density, coalesce(m.n, 0) AS seeds,
       k.planned_seeds, k.failed_seeds,
       m.mean, m.std, CASE WHEN m.mean > 0 THEN m.std / m.mean END AS cv,
       (SELECT t.t975 FROM t_quantiles t WHERE t.df <= m.n - 1 ORDER BY t.df DESC LIMIT 1)
         * m.std / sqrt(m.n) AS ci95,
       m.min_success, m.max_success,
       m.collision, m.collision_std, m.timeout, m.timeout_std,
       m.collision_vehicle, m.collision_pedestrian, m.collision_static
FROM cells c
LEFT JOIN moments m ON m.variant = c.variant AND m.town = c.town
  AND m.weather_split = c.weather_split AND m.density = c.density
LEFT JOIN seed_counts k ON k.variant = c.variant AND k.town = c.town
  AND k.weather_split = c.weather_split AND k.density = c.density;
)sql",
      // v6: the latest progress of each job's latest attempt, as the coordinator
      // last committed it; `vabs status` and the dashboard show it for the running jobs.
      R"sql(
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
)sql",
      // v7: the work of every attempt, so that a job's compute time is that of all its
      // attempts; and when an attempt began to run on its worker (NULL while it waits there,
      // prefetched behind the worker's running job).
      R"sql(
ALTER TABLE job_attempts ADD COLUMN run_started_at TEXT;
ALTER TABLE job_attempts ADD COLUMN wall_s REAL;
ALTER TABLE jobs ADD COLUMN run_started_at TEXT;
)sql",
  };
  return kMigrations;
}

}  // namespace vabs::results
