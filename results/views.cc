// The statistics views of the study file and their upkeep.
#include "results/views.h"

#include "results/db.h"
#include "results/statistics.h"

namespace vabs::results {

namespace {

// One evaluation run: one model, one condition, one repetition.
constexpr char kRunRates[] = R"sql(CREATE VIEW run_rates AS
SELECT variant, training_seed, town, weather_split, lower(density) AS density, repetition,
       count(*) AS episodes,
       100.0 * sum(outcome = 'success') / count(*) AS success,
       100.0 * sum(outcome LIKE 'collision%') / count(*) AS collision,
       100.0 * sum(outcome = 'collision_vehicle') / count(*) AS collision_vehicle,
       100.0 * sum(outcome = 'collision_pedestrian') / count(*) AS collision_pedestrian,
       100.0 * sum(outcome = 'collision_static') / count(*) AS collision_static,
       100.0 * sum(outcome = 'timeout') / count(*) AS timeout
FROM episodes
GROUP BY variant, training_seed, town, weather_split, lower(density), repetition)sql";

// One trained model in one condition: the mean over its evaluation repetitions.
constexpr char kSeedRates[] = R"sql(CREATE VIEW seed_rates AS
SELECT variant, training_seed, town, weather_split, density,
       count(*) AS repetitions, sum(episodes) AS episodes,
       avg(success) AS success, avg(collision) AS collision,
       avg(collision_vehicle) AS collision_vehicle,
       avg(collision_pedestrian) AS collision_pedestrian,
       avg(collision_static) AS collision_static, avg(timeout) AS timeout
FROM run_rates
GROUP BY variant, training_seed, town, weather_split, density)sql";

// Every (model, condition) the study planned: its evaluate jobs in any state, plus any cell
// that has episodes. state is the job's ('done' for episodes), and 'failed' also when a job
// upstream of it failed (its training, say), since such a job will never run.
constexpr char kPlannedCells[] = R"sql(CREATE VIEW planned_cells AS
WITH RECURSIVE blocked(key) AS (
  SELECT key FROM jobs WHERE state = 'failed'
  UNION
  SELECT i.job_key FROM job_inputs i JOIN blocked b ON i.input_key = b.key)
SELECT variant, training_seed, town, weather_split, lower(density) AS density,
       CASE WHEN key IN (SELECT key FROM blocked) THEN 'failed' ELSE state END AS state
FROM jobs WHERE stage = 'evaluate' AND training_seed IS NOT NULL
UNION
SELECT DISTINCT variant, training_seed, town, weather_split, lower(density), 'done'
FROM episodes)sql";

// The paper's "O": per model, the mean of its densities. A model that lacks a density the
// study evaluates (for that variant, town and split) has no overall row rather than a
// biased one.
constexpr char kSeedRatesOverall[] = R"sql(CREATE VIEW seed_rates_overall AS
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
WHERE m.densities = p.densities)sql";


constexpr char kSeedRatesAll[] = R"sql(CREATE VIEW seed_rates_all AS
SELECT * FROM seed_rates UNION ALL SELECT * FROM seed_rates_overall)sql";

// Planned / finished / failed training seeds per cell (overall: over all densities), so a
// table with a missing seed says so instead of quietly reporting a smaller std.
constexpr char kSeedCounts[] = R"sql(CREATE VIEW seed_counts AS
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
GROUP BY c.variant, c.town, c.weather_split, c.density)sql";

// Paper Table II: across training seeds, per (variant, town, weather split, density).
// std = sqrt((sum x^2 - (sum x)^2 / n) / (n - 1)); cv = std / mean; ci95 is the half-width
// of the 95 % t interval of the mean. NULL where undefined (n < 2, mean 0).
// A row for every planned cell, also one with no finished seed yet (seeds = 0,
// statistics NULL), so the shell shows "0/3 seeds" where vabs report does.
constexpr char kSeedStats[] = R"sql(CREATE VIEW seed_stats AS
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
  AND k.weather_split = c.weather_split AND k.density = c.density)sql";

// Paper Table III: the spread over evaluation repetitions of one model, kept apart from the
// spread over training seeds.
constexpr char kRepetitionStats[] = R"sql(CREATE VIEW repetition_stats AS
WITH sums AS (
  SELECT variant, training_seed, town, weather_split, density, count(*) AS n,
         sum(success) AS s1, sum(success * success) AS s2
  FROM run_rates GROUP BY variant, training_seed, town, weather_split, density)
SELECT variant, training_seed, town, weather_split, density, n AS repetitions,
       s1 / n AS mean,
       CASE WHEN n > 1 THEN sqrt(max(0.0, (s2 - s1 * s1 / n) / (n - 1))) END AS std
FROM sums)sql";

}  // namespace

const std::vector<View>& Views() {
  static const std::vector<View> kViews = {
      {"run_rates", kRunRates},
      {"seed_rates", kSeedRates},
      {"planned_cells", kPlannedCells},
      {"seed_rates_overall", kSeedRatesOverall},
      {"seed_rates_all", kSeedRatesAll},
      {"seed_counts", kSeedCounts},
      {"seed_stats", kSeedStats},
      {"repetition_stats", kRepetitionStats},
  };
  return kViews;
}

namespace {

Result<bool> ViewsCurrent(Db& db) {
  VABS_ASSIGN_OR_RETURN(Statement q,
                        db.Prepare("SELECT name, sql FROM sqlite_master WHERE type = 'view'"));
  size_t found = 0;
  bool same = true;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, q.Step());
    if (!row) break;
    ++found;
    bool known = false;
    for (const View& v : Views()) {
      if (q.ColumnText(0) == v.name) known = q.ColumnText(1) == v.sql;
    }
    same = same && known;
  }
  return same && found == Views().size();
}

Result<bool> TQuantilesCurrent(Db& db) {
  VABS_ASSIGN_OR_RETURN(Statement q, db.Prepare("SELECT df, t975 FROM t_quantiles ORDER BY df"));
  const auto& table = StudentT975Table();
  size_t i = 0;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, q.Step());
    if (!row) break;
    if (i >= table.size() || q.ColumnInt(0) != table[i].df ||
        q.ColumnDouble(1) != table[i].t975) {
      return false;
    }
    ++i;
  }
  return i == table.size();
}

Status RecreateViews(Db& db) {
  std::vector<std::string> old;
  {
    VABS_ASSIGN_OR_RETURN(Statement q,
                          db.Prepare("SELECT name FROM sqlite_master WHERE type = 'view'"));
    while (true) {
      VABS_ASSIGN_OR_RETURN(bool row, q.Step());
      if (!row) break;
      old.push_back(q.ColumnText(0));
    }
  }
  for (const std::string& name : old) {
    VABS_RETURN_IF_ERROR(db.Exec("DROP VIEW IF EXISTS \"" + name + "\""));
  }
  for (const View& v : Views()) {
    VABS_RETURN_IF_ERROR(db.Exec(v.sql).WithContext(std::string("creating view ") + v.name));
  }
  return Status::Ok();
}

Status RewriteTQuantiles(Db& db) {
  VABS_RETURN_IF_ERROR(db.Exec("DELETE FROM t_quantiles"));
  VABS_ASSIGN_OR_RETURN(Statement insert,
                        db.Prepare("INSERT INTO t_quantiles(df, t975) VALUES (?1, ?2)"));
  for (const TQuantile& row : StudentT975Table()) {
    insert.Bind(1, row.df).Bind(2, row.t975);
    VABS_RETURN_IF_ERROR(insert.Run());
  }
  return Status::Ok();
}

}  // namespace

Status SyncDerivedObjects(Db& db) {
  VABS_ASSIGN_OR_RETURN(const bool views_current, ViewsCurrent(db));
  VABS_ASSIGN_OR_RETURN(const bool t_current, TQuantilesCurrent(db));
  if (views_current && t_current) return Status::Ok();
  VABS_RETURN_IF_ERROR(db.Begin());
  Status s = views_current ? Status::Ok() : RecreateViews(db);
  if (s.ok() && !t_current) s = RewriteTQuantiles(db);
  if (!s.ok()) {
    (void)db.Rollback();
    return s.WithContext("bringing the statistics views up to date");
  }
  return db.Commit();
}

}  // namespace vabs::results
