// Table II of the report (results/report_tables.h): per variant, town and weather split, the
// success rate of every training seed with its mean, std, CV, 95 % interval and evaluation
// noise.
#include <algorithm>
#include <cstdio>
#include <map>
#include <set>
#include <tuple>

#include "results/report_tables.h"
#include "results/statistics.h"

namespace vabs::results {

using nlohmann::json;

namespace {

// (variant, town, weather split): one block of Table II.
struct BlockKey {
  std::string variant, town, split;
  auto operator<=>(const BlockKey&) const = default;
};
// A block and a density (or "overall"): one row of Table II.
using CellKey = std::pair<BlockKey, std::string>;

// What Table II is made of: per block its planned seeds and densities, per cell the seeds that
// failed, the finished seeds' rates and its seed_stats row (none before a seed finished).
struct TableIICells {
  std::map<BlockKey, std::set<int64_t>> seeds;
  std::map<BlockKey, std::set<std::string>> densities;
  std::map<CellKey, std::set<int64_t>> failed;
  std::map<CellKey, std::map<int64_t, double>> per_seed;
  // The binomial variance (points²) of each finished seed's rate: of its episodes in a
  // density, of the mean of its densities overall.
  std::map<CellKey, std::map<int64_t, double>> per_seed_noise;
  std::map<CellKey, const StatsRow*> stats;
};

// Planned seeds and densities per block, from the jobs and the episodes.
Status ReadPlannedCells(Db& db, TableIICells* cells) {
  VABS_ASSIGN_OR_RETURN(Statement st, db.Prepare("SELECT variant, town, weather_split, density, "
                                                 "training_seed, state FROM planned_cells"));
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    BlockKey key{st.ColumnText(0), st.ColumnText(1), st.ColumnText(2)};
    cells->seeds[key].insert(st.ColumnInt(4));
    cells->densities[key].insert(st.ColumnText(3));
    if (st.ColumnText(5) == "failed") {
      cells->failed[{key, st.ColumnText(3)}].insert(st.ColumnInt(4));
    }
  }
  return Status::Ok();
}

// The success rate of every finished seed of every cell, and its evaluation noise.
Status ReadPerSeedRates(Db& db, TableIICells* cells) {
  VABS_ASSIGN_OR_RETURN(Statement st, db.Prepare("SELECT variant, town, weather_split, density, "
                                                 "training_seed, success, episodes FROM "
                                                 "seed_rates_all"));
  // (block, seed) -> the binomial variances of its densities, for the overall row.
  std::map<std::pair<BlockKey, int64_t>, std::vector<double>> densities;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    BlockKey key{st.ColumnText(0), st.ColumnText(1), st.ColumnText(2)};
    const std::string density = st.ColumnText(3);
    const int64_t seed = st.ColumnInt(4);
    cells->per_seed[{key, density}][seed] = st.ColumnDouble(5);
    if (density == "overall") continue;
    const double noise = BinomialVariance(st.ColumnDouble(5), st.ColumnDouble(6));
    cells->per_seed_noise[{key, density}][seed] = noise;
    densities[{key, seed}].push_back(noise);
  }
  // seed_rates_all has an overall row only for a seed with every density of its block.
  for (auto& [cell, rates] : cells->per_seed) {
    if (cell.second != "overall") continue;
    for (const auto& [seed, unused] : rates) {
      cells->per_seed_noise[cell][seed] = VarianceOfMean(densities[{cell.first, seed}]);
    }
  }
  return Status::Ok();
}

// The share of the cell's variance across seeds that its evaluation alone gives.
EvaluationNoise CellNoise(const CellKey& cell, TableIICells& in) {
  std::vector<double> success, variance;
  for (const auto& [seed, rate] : in.per_seed[cell]) {
    success.push_back(rate);
    variance.push_back(in.per_seed_noise[cell][seed]);
  }
  return EvaluationNoiseOf(success, variance);
}

std::string NoiseCell(const EvaluationNoise& noise) {
  if (!noise.share) return "-";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.0f %%", 100.0 * *noise.share);
  return buf;
}

// The blocks in study order of their variant, then by town and weather split.
std::vector<BlockKey> SortedBlocks(const TableIICells& cells,
                                   const std::vector<std::string>& variants) {
  auto rank = [&](const std::string& v) {
    return std::find(variants.begin(), variants.end(), v) - variants.begin();
  };
  std::vector<BlockKey> blocks;
  for (const auto& [key, unused] : cells.seeds) blocks.push_back(key);
  std::sort(blocks.begin(), blocks.end(), [&](const BlockKey& a, const BlockKey& b) {
    return std::tuple(rank(a.variant), a.town, a.split) <
           std::tuple(rank(b.variant), b.town, b.split);
  });
  return blocks;
}

// One row of a block: the task letter, every planned seed's rate ("failed" or "-" without
// one), then mean, std, CV, 95 % CI and the seeds cell.
void AddTableIIRow(const BlockKey& key, const std::string& density, TableIICells& in, Table* t) {
  const auto cell = std::make_pair(key, density);
  std::vector<std::string> cells = {DensityLetter(density)};
  json values = json::object();
  for (int64_t s : in.seeds[key]) {
    auto it = in.per_seed[cell].find(s);
    const bool seed_failed = density == "overall" ? false : in.failed[cell].count(s) > 0;
    if (it != in.per_seed[cell].end()) {
      cells.push_back(FormatRate(it->second));
      values[std::to_string(s)] = it->second;
    } else {
      cells.push_back(seed_failed ? "failed" : "-");
      values[std::to_string(s)] = nullptr;
    }
  }
  json record = {{"variant", key.variant},         {"town", key.town},
                 {"weather_split", key.split},     {"density", density},
                 {"task", DensityLetter(density)}, {"per_seed", values}};
  auto it = in.stats.find(cell);
  if (it != in.stats.end()) {
    const StatsRow& r = *it->second;
    cells.push_back(Fixed2(r.mean));
    cells.push_back(OptFixed2(r.std));
    cells.push_back(OptFixed2(r.cv));
    cells.push_back(r.ci95 ? "±" + Fixed2(*r.ci95) : "-");
    const EvaluationNoise noise = CellNoise(cell, in);
    cells.push_back(NoiseCell(noise));
    cells.push_back(SeedsCell(r.seeds, r.planned, r.failed));
    record.update({{"evaluation_noise",
                    {{"binomial_variance", noise.binomial_variance},
                     {"seed_variance", OptJson(noise.seed_variance)},
                     {"share", OptJson(noise.share)}}}});
    record.update({{"mean", r.mean},
                   {"std", OptJson(r.std)},
                   {"cv", OptJson(r.cv)},
                   {"ci95", OptJson(r.ci95)},
                   {"seeds", r.seeds},
                   {"planned_seeds", r.planned},
                   {"failed_seeds", r.failed}});
  } else {
    for (int i = 0; i < 5; ++i) cells.push_back("-");
    const int n_failed = static_cast<int>(in.failed[cell].size());
    cells.push_back(SeedsCell(0, static_cast<int>(in.seeds[key].size()), n_failed));
    record.update({{"mean", nullptr},
                   {"std", nullptr},
                   {"cv", nullptr},
                   {"ci95", nullptr},
                   {"evaluation_noise", nullptr},
                   {"seeds", 0},
                   {"planned_seeds", in.seeds[key].size()},
                   {"failed_seeds", n_failed}});
  }
  t->rows.push_back(std::move(cells));
  t->records.push_back(std::move(record));
}

// One block of Table II: its densities in E / R / D order, then the overall row.
Table TableIIBlock(const BlockKey& key, TableIICells& in) {
  Table t;
  t.id = "table2";
  t.title = "Table II: " + key.variant + " - " + key.town + ", " + SplitLabel(key.split) +
            " - success rate (%) per training seed";
  t.headers = {"Task"};
  for (int64_t s : in.seeds[key]) t.headers.push_back("Seed " + std::to_string(s));
  for (const char* h : {"Mean", "Std", "CV", "95% CI", "Eval noise", "Seeds"}) {
    t.headers.push_back(h);
  }
  std::vector<std::string> rows(in.densities[key].begin(), in.densities[key].end());
  std::sort(rows.begin(), rows.end(),
            [](const auto& a, const auto& b) { return DensityOrder(a) < DensityOrder(b); });
  rows.push_back("overall");
  for (const auto& density : rows) AddTableIIRow(key, density, in, &t);
  t.note =
      "Std is the sample standard deviation (n - 1) across training seeds, CV = std / "
      "mean, 95% CI the half-width of the t interval of the mean; O is the mean of the "
      "densities of each seed. Eval noise: the share of the variance across seeds that the "
      "evaluation alone would give, the seeds' mean binomial variance p (1 - p) / (n - 1) "
      "over their n episodes (O: that of a mean of the densities) against the seeds' variance; "
      "near or above 100 % the seeds differ by no more than their evaluation can tell.";
  return t;
}

}  // namespace

Result<std::vector<Table>> BuildTableII(Db& db, const std::vector<std::string>& variants,
                                         const std::vector<StatsRow>& stats) {
  TableIICells cells;
  VABS_RETURN_IF_ERROR(ReadPlannedCells(db, &cells));
  VABS_RETURN_IF_ERROR(ReadPerSeedRates(db, &cells));
  for (const auto& r : stats) cells.stats[{{r.variant, r.town, r.split}, r.density}] = &r;
  std::vector<Table> tables;
  for (const auto& key : SortedBlocks(cells, variants)) {
    tables.push_back(TableIIBlock(key, cells));
  }
  return tables;
}

}  // namespace vabs::results
