// The job kinds' outputs, pinned: a tiny fixed pipeline (collect → abstract, collect perception
// → train_perception → abstract, train_policy) on one compute thread, each output hashed. A
// store reuses a result by its job key, and a key changes only with its kind's version, so a
// change of a job's output that no version bump announces would mix old and new results in a
// shared store. This test fails on any such change.
#include <ATen/Parallel.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "jobs/job.h"
#include "jobs/kinds.h"
#include "jobs/models/checkpoint.h"
#include "shared/hash.h"
#include "tests/jobs/dataset_fixture.h"

namespace vabs::jobs {
namespace {

namespace fs = std::filesystem;

// A result's figures that measure the machine, not the job.
bool Timing(const std::string& metric) {
  return metric.ends_with("_s");  // seconds (train_s, loop_s, policy_s, …) and rates (…_per_s)
}

// The job's deterministic result: its metrics (timings left out), perception figures and curve.
void HashResult(const proto::JobResult& r, Sha256* h) {
  for (const auto& m : r.metrics()) {
    if (Timing(m.name())) continue;
    h->Update(m.name());
    h->UpdateDouble(m.value());
  }
  for (const auto& m : r.perception()) {
    h->Update(m.name());
    h->UpdateDouble(m.value());
  }
  for (const auto& p : r.curve()) {
    h->UpdateU64(static_cast<uint64_t>(p.step()));
    h->UpdateDouble(p.loss());
    h->UpdateDouble(p.val_loss());
    h->UpdateDouble(p.learning_rate());
  }
}

// Every file under `dir`, by relative path; a model file without its training time.
void HashFiles(const std::string& dir, Sha256* h) {
  std::vector<std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) files.push_back(fs::relative(e.path(), dir).string());
  }
  std::sort(files.begin(), files.end());
  for (const auto& f : files) {
    h->Update(f);
    std::string bytes = testing::ReadFile(dir + "/" + f);
    if (f.ends_with(".ckpt")) {
      auto ckpt = DecodeCheckpoint(bytes, f);
      ASSERT_TRUE(ckpt.ok()) << ckpt.status().ToString();
      auto config = nlohmann::json::parse(ckpt->config_json);
      if (config.contains("training")) config["training"].erase("train_s");
      bytes = ckpt->kind + config.dump() + ckpt->payload;
    }
    h->UpdateU64(bytes.size());
    h->Update(bytes);
  }
}

class JobGolden : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { root_ = new testing::ScratchDir("golden"); }
  static void TearDownTestSuite() { delete root_; }

  // Runs `spec` into the scratch store on one thread; the hash of its outputs and result.
  static std::string Run(const proto::JobSpec& spec) {
    JobContext context;
    context.store_root = root_->path();
    context.output_dir = root_->path() + "/" + spec.key();
    context.threads = 1;
    fs::create_directories(context.output_dir);
    auto r = RunJob(spec, context);
    EXPECT_TRUE(r.ok()) << spec.key() << ": " << r.status().ToString();
    if (!r.ok()) return "";
    EXPECT_TRUE(r->ok()) << spec.key() << ": " << r->error();
    Sha256 h;
    HashResult(*r, &h);
    HashFiles(context.output_dir, &h);
    return h.HexDigest();
  }

  static testing::ScratchDir* root_;
};
testing::ScratchDir* JobGolden::root_ = nullptr;

proto::JobSpec Collect(const std::string& key, bool perception, int frames,
                       const std::vector<int>& weathers = {1, 3}) {
  proto::JobSpec spec;
  spec.set_kind(proto::COLLECT);
  spec.set_key(key);
  spec.set_seed(7);
  auto* c = spec.mutable_collect();
  c->set_town("Town01");
  for (int w : weathers) c->add_weathers(w);
  c->set_frames(frames);
  c->set_perception(perception);
  c->set_image_width(64);
  c->set_image_height(32);
  return spec;
}

proto::Variant Priv6() {
  proto::Variant v;
  v.set_name("priv6");
  v.mutable_privileged()->set_classes(proto::SIX);
  return v;
}

proto::Variant Standard6() {
  proto::Variant v;
  v.set_name("standard6");
  v.mutable_standard()->set_classes(proto::SIX);
  v.mutable_standard()->set_labelled_images(8);
  return v;
}

proto::JobSpec Abstract(const std::string& key, const proto::Variant& v,
                        const std::vector<std::string>& inputs) {
  proto::JobSpec spec;
  spec.set_kind(proto::ABSTRACT);
  spec.set_key(key);
  spec.set_seed(3);
  *spec.mutable_abstract()->mutable_variant() = v;
  for (const auto& i : inputs) spec.add_input_keys(i);
  return spec;
}

TEST_F(JobGolden, ThePinnedJobOutputsAreUnchanged) {
  struct Job {
    const char* kind;  // its name in shared/job_kinds.cc
    proto::JobSpec spec;
    const char* pinned;
  };
  proto::JobSpec perception;
  perception.set_kind(proto::TRAIN_PERCEPTION);
  perception.set_key("train_perception");
  perception.set_seed(5);
  *perception.mutable_train_perception()->mutable_variant() = Standard6();
  perception.mutable_train_perception()->mutable_perception()->set_iterations(2);
  perception.mutable_train_perception()->mutable_perception()->set_batch(4);
  perception.add_input_keys("collect_perception");

  proto::JobSpec policy;
  policy.set_kind(proto::TRAIN_POLICY);
  policy.set_key("train_policy");
  policy.set_seed(11);
  *policy.mutable_train_policy()->mutable_variant() = Priv6();
  policy.mutable_train_policy()->mutable_policy()->set_backbone("resnet_small");
  policy.mutable_train_policy()->mutable_policy()->set_iterations(3);
  policy.mutable_train_policy()->mutable_policy()->set_batch(30);
  policy.mutable_train_policy()->mutable_policy()->set_learning_rate(1e-3);
  policy.add_input_keys("abstract_priv6");

  // RGB through the photometric augmentation, braking frames drawn more often.
  proto::JobSpec rgb_policy = policy;
  rgb_policy.set_key("train_policy_rgb");
  rgb_policy.mutable_train_policy()->mutable_variant()->set_name("rgb");
  rgb_policy.mutable_train_policy()->mutable_variant()->mutable_rgb();
  rgb_policy.mutable_train_policy()->mutable_policy()->set_rgb_augment(true);
  rgb_policy.mutable_train_policy()->mutable_policy()->set_brake_oversample(3.0);
  rgb_policy.clear_input_keys();
  rgb_policy.add_input_keys("collect_control");

  // A target-speed head for the speed controller, learnt as a quantile.
  proto::JobSpec speed_policy = policy;
  speed_policy.set_key("train_policy_speed_control");
  speed_policy.mutable_train_policy()->mutable_policy()->set_speed_control(true);
  speed_policy.mutable_train_policy()->mutable_policy()->set_target_speed_quantile(0.3);

  proto::JobSpec hybrid = perception;
  hybrid.set_key("train_perception_hybrid");
  hybrid.mutable_train_perception()->mutable_variant()->set_name("hybrid");
  hybrid.mutable_train_perception()->mutable_variant()->mutable_hybrid()->set_labelled_images(8);
  hybrid.mutable_train_perception()->mutable_variant()->mutable_hybrid()->set_label_error_px(4);

  const std::vector<Job> jobs = {
      {"collect", Collect("collect_control", false, 60),
       "3cc2900e94f9092a46f8ed6541c9f1e2a0d17f64f88638dc6ea6f75c6ad91b68"},
      {"collect", Collect("collect_perception", true, 8),
       "e6ef087515807ac4073fcdbafe77e3bff6c676628952b02251d00392f8b987ce"},
      // The rendering in rain (6) and the test weathers (10, 14).
      {"collect", Collect("collect_weather6", true, 4, {6}),
       "807ec3358bf082582a5bdc024d1159115885e3988cf32453267b9b8500643638"},
      {"collect", Collect("collect_weather10", true, 4, {10}),
       "615fc1cc356df8f06ab95842e8130f1c5f12caae62a897fbf13945bb88d52d5c"},
      {"collect", Collect("collect_weather14", true, 4, {14}),
       "8855145f7e238609eeb563345635856b2e99db0f4552f552413ca6d8048e8dce"},
      {"abstract", Abstract("abstract_priv6", Priv6(), {"collect_control"}),
       "83cd4477816af8cf688a27156398d58fba6eac9241ada2cdea8d433819263a22"},
      {"train_perception", perception,
       "4be21364d989cd032c59d9dca6c3bc679c8a5f7fe0b25a8c74ac02874f1197ba"},
      {"abstract", Abstract("abstract_standard6", Standard6(),
                            {"collect_control", "train_perception"}),
       "4561f202c93d6a5696ba85450bf5150f3a05a12652aaf92e0544a5cebaf1e08e"},
      {"train_perception", hybrid,
       "b6ec210e33e4b4c6242f9d9f5239e41b465b50c2003182284c5767c8901be16e"},
      {"train_policy", policy,
       "c08d100c46007a2fbec200e22c6d3846e09f39841fb66c614e012124bfc18a5e"},
      {"train_policy", speed_policy,
       "d41d385b64c20b219bc639abd4b8e73e33a965b1f1732cef3bdaaf89f547652d"},
      {"train_policy", rgb_policy,
       "4d9c41029c9f1aef452db5c1b5523478bf2ab04e1d4298c883db51f5e4fb95ba"},
  };
  for (const Job& job : jobs) {
    // A job computes on its own thread count, whatever the process ran before it: the
    // Standard abstraction follows a job that left torch at two threads.
    const bool after_two_threads = job.spec.key() == "abstract_standard6";
    if (after_two_threads) SetComputeThreads(2);
    const std::string now = Run(job.spec);
    if (after_two_threads) {
      EXPECT_EQ(at::get_num_threads(), 1) << job.spec.key() << " ran on the threads it found";
    }
    EXPECT_EQ(now, job.pinned)
        << job.spec.key() << ": behaviour changed: bump kind version " << job.kind
        << " (shared/job_kinds.cc) and update the pinned hash of " << job.spec.key()
        << " (tests/jobs/golden_test.cc) to " << now;
  }
}

}  // namespace
}  // namespace vabs::jobs
