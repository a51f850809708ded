// The learning jobs end to end with real data: a tiny study through `vabs local`
// (collect → train_perception → abstract → train_policy → evaluate at 64×32), then the SQLite
// rows and the stored abstraction checked: the privileged and the Standard chains, the
// perception metrics per weather, camera and class, and the cross-perception row.
#include <gtest/gtest.h>

#include <map>
#include <set>

#include "jobs/dataset/annotation.h"
#include "jobs/dataset/shard.h"
#include "results/db.h"
#include "tests/e2e/process.h"

namespace vabs::testing {
namespace {

constexpr char kStudy[] = R"(name: "tiny-learning"
seed: 11
collect { town: "Town01" weathers: [1, 8] control_frames: 90 perception_images: 24
          image_width: 64 image_height: 32 }
evaluate { town: "Town02" weathers: [10] routes: 1 repetitions: 1 cross_perception: true }
densities: [EMPTY]
training_seeds: [1]
policy { backbone: "resnet_small" iterations: 4 batch: 8 learning_rate: 2e-4 }
perception { iterations: 4 batch: 4 learning_rate: 1e-3 }
variant { name: "priv6" privileged { classes: SIX } }
variant { name: "std6" standard { classes: SIX labelled_images: 24 } }
)";

struct Job {
  std::string key, kind, stage, variant, state, error;
};

std::vector<Job> ReadJobs(results::Db& db) {
  std::vector<Job> out;
  auto q = db.Prepare("SELECT key, kind, stage, variant, state, coalesce(error, '') FROM jobs");
  EXPECT_TRUE(q.ok());
  while (q.ok()) {
    auto row = q->Step();
    if (!row.ok() || !*row) break;
    out.push_back({q->ColumnText(0), q->ColumnText(1), q->ColumnText(2), q->ColumnText(3),
                   q->ColumnText(4), q->ColumnText(5)});
  }
  return out;
}

int64_t Count(results::Db& db, const std::string& sql) {
  auto v = db.QueryInt(sql);
  EXPECT_TRUE(v.ok()) << sql << ": " << v.status().ToString();
  return v.ok() ? *v : -1;
}

const Job* Find(const std::vector<Job>& jobs, const std::string& stage,
                const std::string& variant = "") {
  for (const auto& j : jobs) {
    if (j.stage == stage && (variant.empty() || j.variant == variant)) return &j;
  }
  return nullptr;
}

TEST(Learning, TinyStudyRunsTheRealJobsThroughVabsLocal) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, kStudy);
  const std::string db_path = dir / "study.db";
  const std::string store = dir / "store";
  Process local({"local", spec, "--workers", "2", "--db", db_path, "--store", store,
                 "--no-progress", "--json"},
                dir / "local");
  const int rc = local.Wait();

  results::OpenOptions ro;
  ro.read_only = true;
  auto db = results::Db::Open(db_path, ro);
  ASSERT_TRUE(db.ok()) << db.status().ToString() << "\n" << local.err();
  const auto jobs = ReadJobs(**db);

  // Collect (both sets) and the privileged chain are real and must all be done.
  for (const char* stage : {"collect_control", "collect_perception"}) {
    const Job* j = Find(jobs, stage);
    ASSERT_NE(j, nullptr) << stage;
    EXPECT_EQ(j->state, "done") << stage << ": " << j->error;
  }
  for (const char* stage : {"abstract", "train_policy", "evaluate"}) {
    const Job* j = Find(jobs, stage, "priv6");
    ASSERT_NE(j, nullptr) << stage;
    EXPECT_EQ(j->state, "done") << stage << ": " << j->error << "\n" << local.err();
  }
  EXPECT_EQ(Count(**db, "SELECT count(*) FROM job_metrics m JOIN jobs j ON j.key = m.job_key"
                       " WHERE j.stage = 'collect_control' AND m.name = 'samples'"
                       " AND m.value = 90"),
            1);
  EXPECT_GE(Count(**db, "SELECT count(*) FROM episodes"), 1);
  EXPECT_GE(Count(**db, "SELECT count(*) FROM training_curves"), 1);
  // Progress: the worker's last PROGRESS goes out before its RESULT, so the file
  // holds where training ended (4 of 4 iterations) and its throughput, of that attempt.
  EXPECT_EQ(Count(**db,
                  "SELECT count(*) FROM job_progress p JOIN jobs j ON j.id = p.job_id"
                  " WHERE j.stage = 'train_policy' AND j.variant = 'priv6'"
                  " AND p.attempt = j.attempts AND p.step = 4 AND p.total_steps = 4"
                  " AND p.samples_per_s > 0 AND p.loss > 0"),
            1);

  // The privileged abstraction in the store: the control set's frames, reduced to 6 classes.
  const Job* abstract = Find(jobs, "abstract", "priv6");
  ASSERT_NE(abstract, nullptr);
  auto reader = jobs::DatasetReader::Open(store + "/" + abstract->key + "/abstraction");
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  EXPECT_EQ(reader->num_samples(), 90);
  EXPECT_EQ(reader->format().width, 64);
  EXPECT_EQ(reader->format().height, 32);
  EXPECT_FALSE(reader->format().has_rgb);
  EXPECT_EQ(reader->format().labels_kind, "reduced:6");
  std::set<int> ids;
  std::set<int> cameras;
  for (int s = 0; s < reader->num_shards(); ++s) {
    auto shard = reader->ReadShard(s);
    ASSERT_TRUE(shard.ok()) << shard.status().ToString();
    for (const auto& sample : *shard) {
      cameras.insert(static_cast<int>(sample.camera));
      for (uint8_t v : sample.labels) ids.insert(v);
    }
  }
  for (int v : ids) EXPECT_TRUE(v < 6 || v == jobs::kOutsideClassSet) << v;
  EXPECT_TRUE(ids.count(0)) << "no road in any frame";
  EXPECT_TRUE(ids.count(jobs::kOutsideClassSet)) << "sky and buildings must be outside SIX";
  EXPECT_EQ(cameras.size(), 3u) << "the control set has three cameras";

  const Job* train = Find(jobs, "train_perception", "std6");
  ASSERT_NE(train, nullptr);
  EXPECT_EQ(rc, 0) << local.err();
  EXPECT_EQ(train->state, "done") << train->error;
  EXPECT_EQ(Find(jobs, "abstract", "std6")->state, "done");
  EXPECT_EQ(Find(jobs, "evaluate", "std6")->state, "done");
  EXPECT_GE(Count(**db, "SELECT count(*) FROM perception_metrics WHERE variant = 'std6'"
                       " AND name LIKE '%/miou' AND value BETWEEN 0 AND 1"),
            1);
  // Per weather and per camera on the held-out sets; per class on the control set (abstract).
  EXPECT_GE(Count(**db, "SELECT count(*) FROM perception_metrics WHERE variant = 'std6'"
                       " AND name = 'town02_test/weather10/iou/road'"),
            1);
  EXPECT_GE(Count(**db, "SELECT count(*) FROM perception_metrics WHERE variant = 'std6'"
                       " AND name = 'town02_test/camera_left/iou/road'"),
            1);
  EXPECT_EQ(Count(**db, "SELECT count(*) FROM perception_metrics m JOIN jobs j"
                       " ON j.key = m.job_key WHERE j.stage = 'abstract' AND m.variant = 'std6'"
                       " AND m.name = 'control/iou/road' AND m.value BETWEEN 0 AND 1"),
            1);
  // Cross perception: the priv6 policy drove on std6's perception, its own row.
  const Job* cross = Find(jobs, "evaluate", "priv6 on std6");
  ASSERT_NE(cross, nullptr);
  EXPECT_EQ(cross->state, "done") << cross->error;
  EXPECT_EQ(Count(**db, "SELECT count(*) FROM episodes WHERE variant = 'priv6 on std6'"), 1);
  EXPECT_EQ(Count(**db, "SELECT count(*) FROM job_inputs i JOIN jobs j ON j.key = i.job_key"
                       " WHERE j.variant = 'priv6 on std6'"),
            2);
}

}  // namespace
}  // namespace vabs::testing
