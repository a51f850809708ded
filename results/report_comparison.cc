// Comparisons of two variants' training seeds (results/report_tables.h): within one study file
// (every variant against the first, or --compare A B) and across two files.
#include <algorithm>
#include <cstdio>
#include <map>
#include <set>
#include <tuple>

#include "results/report_tables.h"
#include "results/statistics.h"
#include "shared/rng.h"

namespace vabs::results {
namespace {

using nlohmann::json;

std::string Interval(const std::optional<double>& lo, const std::optional<double>& hi) {
  return lo && hi ? "[" + Fixed2(*lo) + ", " + Fixed2(*hi) + "]" : "-";
}

}  // namespace

Result<std::map<std::string, SeedValues>> ReadSeedValues(Db& db) {
  VABS_ASSIGN_OR_RETURN(Statement st, db.Prepare("SELECT variant, town, weather_split, density, "
                                                 "training_seed, success FROM seed_rates_all"));
  std::map<std::string, SeedValues> out;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    out[st.ColumnText(0)][{st.ColumnText(1), st.ColumnText(2), st.ColumnText(3)}]
       [st.ColumnInt(4)] = st.ColumnDouble(5);
  }
  return out;
}

// The comparison of variant `a` against `b`, one row per cell that either has seeds in.
Table ComparisonTable(const std::string& a, const std::string& b,
                      const std::map<std::string, SeedValues>& values) {
  Table t;
  t.id = "comparison";
  t.title = "Comparison: " + a + " - " + b + ", difference of mean success rate (points)";
  t.headers = {"Town",           "Weather",       "Task",         "Mean " + a,
               "Mean " + b,      "Diff",          "Welch 95% CI", "Welch df",
               "Bootstrap 95% CI", "P(" + a + " > " + b + ")", "Seeds", "Seeds needed"};
  t.note =
      "Diff = mean(" + a + ") - mean(" + b +
      ") across training seeds. Welch: t interval with Welch-Satterthwaite df. Bootstrap: "
      "percentile interval of " + std::to_string(kBootstrapResamples) +
      " stratified resamples (each variant's seeds resampled with replacement; seeded, "
      "deterministic). P(A > B): share of all seed pairs where A beats B, ties 1/2. Seeds "
      "needed: smallest n per side with t(0.975, df(n)) * sqrt((sA^2 + sB^2) / n) < |Diff|, "
      "df(n) = (n - 1) (sA^2 + sB^2)^2 / (sA^4 + sB^4): the Welch interval would exclude 0 if "
      "the observed difference and spreads held (about 50 % power, not a power analysis).";
  static const SeedValues kNone;
  const auto ita = values.find(a), itb = values.find(b);
  const SeedValues& va = ita == values.end() ? kNone : ita->second;
  const SeedValues& vb = itb == values.end() ? kNone : itb->second;
  std::set<std::tuple<std::string, std::string, std::string>> cells;
  for (const auto& [cell, unused] : va) cells.insert(cell);
  for (const auto& [cell, unused] : vb) cells.insert(cell);
  std::vector<std::tuple<std::string, std::string, std::string>> order(cells.begin(), cells.end());
  std::sort(order.begin(), order.end(), [](const auto& x, const auto& y) {
    return std::tuple(std::get<0>(x), std::get<1>(x), DensityOrder(std::get<2>(x))) <
           std::tuple(std::get<0>(y), std::get<1>(y), DensityOrder(std::get<2>(y)));
  });
  for (const auto& cell : order) {
    const auto& [town, split, density] = cell;
    std::vector<double> xa, xb;
    if (auto it = va.find(cell); it != va.end()) {
      for (const auto& [seed, v] : it->second) xa.push_back(v);
    }
    if (auto it = vb.find(cell); it != vb.end()) {
      for (const auto& [seed, v] : it->second) xb.push_back(v);
    }
    // A seed per cell, so that each row's bootstrap is reproducible on its own.
    const uint64_t seed = DeriveSeed(HashName(a + "\n" + b),
                                     HashName(town + "\n" + split + "\n" + density));
    const Comparison c = Compare(xa, xb, seed);
    const bool both = c.n_a > 0 && c.n_b > 0;
    std::string needed = "-";
    if (c.seeds_needed) {
      needed = (c.seeds_needed_capped ? "> " : "") + std::to_string(*c.seeds_needed);
    }
    char df[32] = "-", poi[32] = "-";
    if (c.welch_df) std::snprintf(df, sizeof df, "%.1f", *c.welch_df);
    if (c.p_improvement) std::snprintf(poi, sizeof poi, "%.2f", *c.p_improvement);
    t.rows.push_back({town, SplitLabel(split), DensityLetter(density),
                      c.n_a > 0 ? Fixed2(c.mean_a) : "-", c.n_b > 0 ? Fixed2(c.mean_b) : "-",
                      both ? Fixed2(c.diff) : "-", Interval(c.welch_lo, c.welch_hi), df,
                      Interval(c.boot_lo, c.boot_hi), poi,
                      std::to_string(c.n_a) + " / " + std::to_string(c.n_b), needed});
    t.records.push_back(
        {{"variant_a", a},
         {"variant_b", b},
         {"town", town},
         {"weather_split", split},
         {"density", density},
         {"task", DensityLetter(density)},
         {"seeds_a", c.n_a},
         {"seeds_b", c.n_b},
         {"mean_a", c.n_a > 0 ? json(c.mean_a) : json(nullptr)},
         {"mean_b", c.n_b > 0 ? json(c.mean_b) : json(nullptr)},
         {"diff", both ? json(c.diff) : json(nullptr)},
         {"welch", {{"lo", OptJson(c.welch_lo)}, {"hi", OptJson(c.welch_hi)},
                    {"df", OptJson(c.welch_df)}}},
         {"bootstrap", {{"lo", OptJson(c.boot_lo)}, {"hi", OptJson(c.boot_hi)},
                        {"resamples", c.resamples}}},
         {"p_improvement", OptJson(c.p_improvement)},
         {"seeds_needed_per_side", c.seeds_needed ? json(*c.seeds_needed) : json(nullptr)},
         {"seeds_needed_capped", c.seeds_needed_capped}});
  }
  return t;
}

Result<Report> BuildComparisonReport(Db& db, const std::string& a, const std::string& b) {
  VABS_RETURN_IF_ERROR(RegisterStatisticsFunctions(db));
  Report report;
  VABS_ASSIGN_OR_RETURN(std::vector<std::string> variants, VariantOrder(db));
  for (const std::string* v : {&a, &b}) {
    if (std::find(variants.begin(), variants.end(), *v) != variants.end()) continue;
    std::string known;
    for (const auto& name : variants) known += (known.empty() ? "" : ", ") + name;
    return Status::NotFound("--compare: variant \"" + *v + "\" is not in " + db.path() +
                            (known.empty() ? std::string("; it has no variants yet")
                                           : "; its variants are: " + known));
  }
  if (a == b) {
    return Status::InvalidArgument("--compare " + a + " " + b +
                                   ": name two different variants");
  }
  VABS_ASSIGN_OR_RETURN(report.study, StudyNames(db));
  VABS_ASSIGN_OR_RETURN(auto seed_values, ReadSeedValues(db));
  report.tables.push_back(ComparisonTable(a, b, seed_values));
  return report;
}

Result<Report> BuildFilesComparisonReport(Db& a, Db& b, const std::string& label_a,
                                          const std::string& label_b) {
  VABS_RETURN_IF_ERROR(RegisterStatisticsFunctions(a));
  VABS_RETURN_IF_ERROR(RegisterStatisticsFunctions(b));
  VABS_ASSIGN_OR_RETURN(std::vector<std::string> variants_a, VariantOrder(a));
  VABS_ASSIGN_OR_RETURN(std::vector<std::string> variants_b, VariantOrder(b));
  VABS_ASSIGN_OR_RETURN(auto values_a, ReadSeedValues(a));
  VABS_ASSIGN_OR_RETURN(auto values_b, ReadSeedValues(b));
  Report report;
  report.study = label_a + " against " + label_b;
  for (const std::string& v : variants_a) {
    if (std::find(variants_b.begin(), variants_b.end(), v) == variants_b.end()) continue;
    // The same variant name in two files: one side each, named by its file.
    const std::string name_a = v + " (" + label_a + ")", name_b = v + " (" + label_b + ")";
    std::map<std::string, SeedValues> both = {{name_a, values_a[v]}, {name_b, values_b[v]}};
    report.tables.push_back(ComparisonTable(name_a, name_b, both));
  }
  if (report.tables.empty()) {
    std::string names_a, names_b;
    for (const auto& v : variants_a) names_a += (names_a.empty() ? "" : ", ") + v;
    for (const auto& v : variants_b) names_b += (names_b.empty() ? "" : ", ") + v;
    return Status::NotFound("no variant is in both " + label_a + " (" + names_a + ") and " +
                            label_b + " (" + names_b + "); compare files of studies that share "
                            "variant names");
  }
  return report;
}

}  // namespace vabs::results
