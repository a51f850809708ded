// The shared fixture study.
#include "study_fixture.h"

#include <unistd.h>

#include <cstdlib>

#include "results/statistics.h"
#include "shared/proto/study.pb.h"
#include "shared/textproto.h"

namespace vabs::results::testing {
namespace {

constexpr int kEpisodesPerRun = 50;  // 25 routes x weathers {10, 14}

const char* kSpecText = R"pb(
  name: "fixture"
  seed: 2020
  evaluate {
    town: "Town02"
    weathers: [ 10, 14 ]
    routes: 25
    repetitions: 1
  }
  densities: [ EMPTY, REGULAR, DENSE ]
  training_seeds: [ 1, 2, 3, 4, 5 ]
  variant {
    name: "cilrs"
    rgb {}
  }
  variant {
    name: "hybrid"
    hybrid { labelled_images: 1600 label_error_px: 32 }
  }
  variant {
    name: "std6"
    standard { classes: SIX labelled_images: 1600 }
  }
)pb";

Status AddJob(Db& db, const std::string& key, const std::string& kind, const std::string& stage,
              const std::string& variant, int seed, const std::string& density, int repetition,
              const std::string& state) {
  VABS_ASSIGN_OR_RETURN(
      Statement st,
      db.Prepare("INSERT INTO jobs(key, kind, kind_version, seed, spec, state, attempts, "
                 "created_at, started_at, finished_at, wall_s, stage, variant, training_seed, "
                 "density, repetition, town, weather_split) VALUES (?, ?, 1, ?, x'', ?, 1, "
                 "'2026-01-01T00:00:00Z', '2026-01-01T00:00:00Z', ?, 1.0, ?, ?, ?, ?, ?, "
                 "'Town02', ?)"));
  st.Bind(1, key).Bind(2, kind).Bind(3, seed).Bind(4, state);
  if (state == "pending") {
    st.BindNull(5);
  } else {
    st.Bind(5, "2026-01-01T00:10:00Z");
  }
  st.Bind(6, stage).Bind(7, variant).Bind(8, seed).Bind(9, density).Bind(10, repetition);
  st.Bind(11, stage == "evaluate" ? "test" : "");
  return st.Run();
}

// One evaluation run with `success_pct` of its 50 episodes successful.
Status AddRun(Db& db, const std::string& variant, int seed, const std::string& density,
              int repetition, double success_pct, const std::string& state = "done") {
  const std::string key = "evaluate/" + variant + "/" + std::to_string(seed) + "/" + density + "/" +
                          std::to_string(repetition);
  VABS_RETURN_IF_ERROR(
      AddJob(db, key, "evaluate", "evaluate", variant, seed, density, repetition, state));
  if (state != "done") return Status::Ok();
  const int successes = static_cast<int>(success_pct / 100.0 * kEpisodesPerRun + 0.5);
  const int failures = kEpisodesPerRun - successes;
  const int vehicle = failures / 2, static_ = failures / 4;
  VABS_ASSIGN_OR_RETURN(
      Statement st,
      db.Prepare("INSERT INTO episodes(job_key, variant, training_seed, town, weather_split, "
                 "weather, density, repetition, route, outcome, steps, distance_m, "
                 "route_length_m, seed, hit_while_stopped) VALUES (?, ?, ?, 'Town02', 'test', ?, ?, ?, "
                 "?, ?, 100, 50.0, 400.0, ?, ?)"));
  for (int i = 0; i < kEpisodesPerRun; ++i) {
    const char* outcome = "timeout";
    if (i < successes) {
      outcome = "success";
    } else if (i < successes + vehicle) {
      outcome = "collision_vehicle";
    } else if (i < successes + vehicle + static_) {
      outcome = "collision_static";
    }
    st.Bind(1, key).Bind(2, variant).Bind(3, seed).Bind(4, i < 25 ? 10 : 14);
    st.Bind(5, density).Bind(6, repetition).Bind(7, i % 25).Bind(8, outcome).Bind(9, 1000 + i);
    // For even training seeds the first vehicle collision of a run hit a standing ego: 1 of
    // 50 episodes = 2 % for those seeds, so the mean over seeds tells the seeds apart.
    st.Bind(10, static_cast<int64_t>(seed % 2 == 0 && vehicle > 0 && i == successes));
    VABS_RETURN_IF_ERROR(st.Run());
  }
  return Status::Ok();
}

Status AddTraining(Db& db, const std::string& variant, int seed) {
  const std::string key = "train_policy/" + variant + "/" + std::to_string(seed);
  VABS_RETURN_IF_ERROR(
      AddJob(db, key, "train_policy", "train_policy", variant, seed, "", 0, "done"));
  VABS_ASSIGN_OR_RETURN(Statement st,
                        db.Prepare("INSERT INTO training_curves(job_key, variant, training_seed,"
                                   " step, loss) VALUES (?, ?, ?, ?, ?)"));
  for (int step = 0; step <= 1000; step += 50) {
    st.Bind(1, key).Bind(2, variant).Bind(3, seed).Bind(4, step);
    st.Bind(5, 1.0 / (1.0 + step / 100.0) + 0.01 * seed);
    VABS_RETURN_IF_ERROR(st.Run());
  }
  return Status::Ok();
}

}  // namespace

const std::vector<PaperRow>& PaperTableII() {
  static const std::vector<PaperRow> kRows = {
      {"cilrs", "empty", {26, 44, 42, 48, 46}, 41.20, 8.79, 0.21},
      {"cilrs", "regular", {24, 26, 30, 32, 40}, 30.40, 6.23, 0.20},
      {"cilrs", "dense", {0, 2, 4, 4, 18}, 5.60, 7.13, 1.27},
      {"hybrid", "empty", {76, 80, 82, 78, 90}, 81.20, 5.40, 0.06},
      {"hybrid", "regular", {64, 68, 72, 72, 72}, 69.60, 3.57, 0.05},
      {"hybrid", "dense", {28, 22, 18, 34, 22}, 24.80, 6.26, 0.25},
  };
  return kRows;
}

const std::vector<PaperRow>& PaperTableIIIOverall() {
  static const std::vector<PaperRow> kRows = {
      {"cilrs", "overall", {17, 24, 25, 28, 34}, 25.60, 6.18, 0.24},
      {"hybrid", "overall", {55, 56, 57, 61, 61}, 58.00, 2.82, 0.04},
  };
  return kRows;
}

Status WriteFixtureStudy(Db& db, int only_cilrs_seeds) {
  proto::StudySpec spec;
  VABS_RETURN_IF_ERROR(ParseTextProto(kSpecText, "fixture", &spec));
  VABS_RETURN_IF_ERROR(db.Begin());
  auto body = [&]() -> Status {
    VABS_ASSIGN_OR_RETURN(Statement study,
                          db.Prepare("INSERT INTO studies(id, name, seed, spec_text, "
                                     "spec_sha256, created_at) VALUES (1, 'fixture', 2020, ?, "
                                     "'', '2026-01-01T00:00:00Z')"));
    study.Bind(1, std::string(kSpecText));
    VABS_RETURN_IF_ERROR(study.Run());
    VABS_RETURN_IF_ERROR(RecordAnnotationCosts(db, 1, spec));
    for (const auto& row : PaperTableII()) {
      const bool cilrs = std::string(row.variant) == "cilrs";
      for (int s = 0; s < 5; ++s) {
        const bool written = only_cilrs_seeds >= 5 || (cilrs && s < only_cilrs_seeds);
        if (std::string(row.density) == "empty") {
          VABS_RETURN_IF_ERROR(AddTraining(db, row.variant, s + 1));
        }
        VABS_RETURN_IF_ERROR(AddRun(db, row.variant, s + 1, row.density, 0, row.per_seed[s],
                                    written ? "done" : "pending"));
      }
    }
    const std::pair<const char*, std::vector<double>> std6_seed1[] = {
        {"empty", {90, 94, 86}}, {"regular", {70, 74, 78}}, {"dense", {30, 26, 34}}};
    const std::pair<const char*, double> std6_seed2[] = {
        {"empty", 80}, {"regular", 60}, {"dense", 20}};
    const std::string std6_state = only_cilrs_seeds >= 5 ? "done" : "pending";
    VABS_RETURN_IF_ERROR(AddTraining(db, "std6", 1));
    VABS_RETURN_IF_ERROR(AddTraining(db, "std6", 2));
    for (const auto& [density, reps] : std6_seed1) {
      for (int r = 0; r < 3; ++r) {
        VABS_RETURN_IF_ERROR(AddRun(db, "std6", 1, density, r, reps[r], std6_state));
      }
    }
    for (const auto& [density, rate] : std6_seed2) {
      VABS_RETURN_IF_ERROR(AddRun(db, "std6", 2, density, 0, rate, std6_state));
      VABS_RETURN_IF_ERROR(
          AddRun(db, "std6", 3, density, 0, 0, only_cilrs_seeds >= 5 ? "failed" : "pending"));
    }
    // Perception models: std6 seeds 1 and 2 (held-out mIoU 0.72, 0.68; lane marking 0.40 and
    // 0.30 overall, 0.10 in weather 14 for seed 1 only), hybrid seed 1 (mIoU 0.80, vehicle box
    // AP 0.55, its abstraction's vehicle IoU on the control set 0.61).
    const struct {
      const char* variant;
      int seed;
      const char* name;
      double value;
    } kPerception[] = {{"std6", 1, "town02_test/miou", 0.72},
                       {"std6", 2, "town02_test/miou", 0.68},
                       {"std6", 1, "town02_test/iou/lane_marking", 0.40},
                       {"std6", 2, "town02_test/iou/lane_marking", 0.30},
                       {"std6", 1, "town02_test/weather14/iou/lane_marking", 0.10},
                       {"hybrid", 1, "town02_test/miou", 0.80},
                       {"hybrid", 1, "town02_test/ap50/vehicle", 0.55},
                       {"hybrid", 1, "control/iou/vehicle", 0.61}};
    for (const auto& m : kPerception) {
      const std::string key =
          std::string("train_perception/") + m.variant + "/" + std::to_string(m.seed);
      if (db.QueryInt("SELECT count(*) FROM jobs WHERE key = '" + key + "'").value() == 0) {
        VABS_RETURN_IF_ERROR(AddJob(db, key, "train_perception", "train_perception", m.variant,
                                    m.seed, "", 0, "done"));
      }
      VABS_ASSIGN_OR_RETURN(Statement pm, db.Prepare("INSERT INTO perception_metrics(job_key, "
                                                     "variant, training_seed, name, value) "
                                                     "VALUES (?, ?, ?, ?, ?)"));
      pm.Bind(1, key).Bind(2, m.variant).Bind(3, m.seed).Bind(4, m.name).Bind(5, m.value);
      VABS_RETURN_IF_ERROR(pm.Run());
    }
    return db.Exec(
        "INSERT INTO workers(id, hostname, threads, first_seen, last_seen, state, jobs_done) "
        "VALUES ('w1', 'localhost', 1, '2026-01-01T00:00:00Z', '2026-01-01T00:10:00Z', 'busy', "
        "40), ('w2', 'localhost', 1, '2026-01-01T00:00:00Z', '2026-01-01T00:05:00Z', 'lost', 9)");
  };
  Status s = body();
  if (!s.ok()) {
    (void)db.Rollback();
    return s.WithContext("writing the fixture study");
  }
  return db.Commit();
}

Status CreateFixtureStudy(const std::string& path) {
  VABS_ASSIGN_OR_RETURN(std::unique_ptr<Db> db, Db::Open(path));
  return WriteFixtureStudy(*db);
}

std::string MakeTempDir() {
  const char* tmp = std::getenv("TMPDIR");
  std::string pattern = std::string(tmp && *tmp ? tmp : "/tmp") + "/vabs_results_XXXXXX";
  VABS_CHECK(mkdtemp(pattern.data()) != nullptr);
  return pattern;
}

}  // namespace vabs::results::testing
