// A study file with known rows, written once and shared by the results tests, the dashboard
// test and the browser test (through the vabs_results_fixture tool).
#pragma once

#include <string>
#include <vector>

#include "results/db.h"
#include "shared/status.h"

namespace vabs::results::testing {

// The per-seed success rates (%) of the paper's Table II; E / R / D are rates of 50
// episodes (25 routes x 2 test weathers), so every value is a multiple of 2.
struct PaperRow {
  const char* variant;
  const char* density;
  std::vector<double> per_seed;  // seeds 1..5
  double mean, std, cv;          // as printed
};
const std::vector<PaperRow>& PaperTableII();
// The printed "O" rows (their per-seed values are printed rounded, so they are not rates of
// the fixture's episodes): {variant, per-seed, mean, std, cv}.
const std::vector<PaperRow>& PaperTableIIIOverall();

// Writes into `db` (schema already migrated) the fixture study "fixture":
//   cilrs  (rgb)              seeds 1-5, the paper's CILRS E/R/D rates, 1 repetition
//   hybrid (hybrid 1600)      seeds 1-5, the paper's Hybrid E/R/D rates, 1 repetition
//   std6   (standard SIX 1600) seeds 1-3 planned: seed 1 evaluated 3 times (E 90/94/86,
//          R 70/74/78, D 30/26/34), seed 2 once (E 80, R 60, D 20), seed 3's evaluate jobs
//          failed
// Town02, weather split "test". Failures of a cell with f failed episodes: floor(f/2)
// collision_vehicle, then floor(f/4) collision_static, the rest timeout. Also evaluate /
// train_policy jobs (done between 2026-01-01T00:00:00Z and 00:10:00Z), training curves for
// every trained model, perception metrics (std6 mIoU 0.72 / 0.68 for seeds 1 / 2, hybrid
// seed 1 mIoU 0.80 and ap/vehicle 0.55), annotation cost rows and two workers (one busy,
// one lost).
// `only_cilrs_seeds` < 5 writes only that many CILRS seeds and no other variant's episodes
// (a study in progress).
Status WriteFixtureStudy(Db& db, int only_cilrs_seeds = 5);

// Creates `path` (must not exist) with the schema and the full fixture.
Status CreateFixtureStudy(const std::string& path);

// A fresh temporary directory (mkdtemp under $TMPDIR or /tmp).
std::string MakeTempDir();

}  // namespace vabs::results::testing
