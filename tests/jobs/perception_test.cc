// Perception models: a tiny segmentation net overfits a handful of rendered frames,
// training is deterministic, the model file round-trips and rejects damage, the Hybrid paints
// its boxes in priority order, and the metrics match hand-computed values.
#include "jobs/models/perception.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "jobs/dataset/annotation.h"
#include "jobs/models/checkpoint.h"
#include "jobs/models/perception_metrics.h"
#include "jobs/models/perception_net.h"
#include "jobs/models/perception_trainer.h"
#include "jobs/perception_frames.h"
#include "tests/jobs/torch_fixture.h"

namespace vabs::jobs {
namespace {

namespace fs = std::filesystem;

constexpr int kW = 64, kH = 32;

// A few front-camera frames of Town01, rendered small (shared by the tests below).
const std::vector<Sample>& Frames() {
  static const std::vector<Sample> frames = [] {
    FrameSetSpec spec{"test", "Town01", {1}, 4, kW, kH, 42};
    auto f = RenderExpertFrames(spec);
    EXPECT_TRUE(f.ok()) << f.status().ToString();
    return f.ok() ? *f : std::vector<Sample>{};
  }();
  return frames;
}

PerceptionNetConfig TinyConfig(const std::string& kind = "standard") {
  PerceptionNetConfig c = DefaultPerceptionConfig(kind, proto::SIX, kW, kH);
  c.widths = {8, 16, 16, 16};
  c.blocks = {0, 1, 1, 1};
  c.decoder_channels = 16;
  return c;
}

std::vector<PerceptionExample> Examples() {
  std::vector<PerceptionExample> out;
  for (const Sample& s : Frames()) {
    PerceptionExample e;
    e.rgb = s.rgb;
    e.seg = s.labels;
    ReduceLabels(ClassReduction(proto::SIX), &e.seg);
    for (const auto& b : s.boxes) {
      if (b.class_id >= 2 && b.class_id <= 5 && CountsAsTruth(b)) e.boxes.push_back(b);
    }
    out.push_back(std::move(e));
  }
  return out;
}

double MeanIoUOnFrames(PerceptionModel& model) {
  ConfusionMatrix cm(6);
  for (const Sample& s : Frames()) {
    std::vector<std::vector<uint8_t>> out;
    EXPECT_TRUE(model.Abstract({s.rgb.data()}, &out).ok());
    std::vector<uint8_t> gt = s.labels;
    ReduceLabels(ClassReduction(proto::SIX), &gt);
    cm.Add(gt.data(), out[0].data(), gt.size());
  }
  return cm.IoUOf({0, 1});  // road ∪ lane marking: present in every frame
}

PerceptionTrainOptions Options(int iterations, uint64_t seed = 3) {
  PerceptionTrainOptions o;
  o.seed = seed;
  o.iterations = iterations;
  o.batch = 4;
  o.micro_batch = 4;
  o.learning_rate = 5e-3;
  o.augment = false;
  return o;
}

TEST(PerceptionTrainer, TinyNetOverfitsAHandfulOfFrames) {
  ASSERT_EQ(Frames().size(), 4u);
  auto trainer = PerceptionTrainer::Create(TinyConfig(), Options(120), Examples());
  ASSERT_TRUE(trainer.ok()) << trainer.status().ToString();
  PerceptionTrainer& t = **trainer;
  const double loss0 = t.Loss(Examples());
  const double iou0 = MeanIoUOnFrames(t.model());
  for (int it = 0; it < 120; ++it) ASSERT_TRUE(std::isfinite(t.Step(it)));
  const double loss1 = t.Loss(Examples());
  const double iou1 = MeanIoUOnFrames(t.model());
  EXPECT_LT(loss1, 0.5 * loss0) << "loss " << loss0 << " → " << loss1;
  EXPECT_GT(iou1, iou0 + 0.2) << "road ∪ lane IoU " << iou0 << " → " << iou1;
  EXPECT_GT(iou1, 0.8);
}

TEST(PerceptionTrainer, HybridLossFalls) {
  auto trainer = PerceptionTrainer::Create(TinyConfig("hybrid"), Options(60), [] {
    auto ex = Examples();
    for (auto& e : ex) {
      for (auto& v : e.seg) v = v <= 1 ? v : kOutsideClassSet;  // road, lane marking only
    }
    return ex;
  }());
  ASSERT_TRUE(trainer.ok()) << trainer.status().ToString();
  PerceptionTrainer& t = **trainer;
  double first = 0, last = 0;
  for (int it = 0; it < 60; ++it) {
    const double loss = t.Step(it);
    ASSERT_TRUE(std::isfinite(loss));
    if (it < 5) first += loss;
    if (it >= 55) last += loss;
  }
  EXPECT_LT(last, 0.6 * first);
  std::vector<PerceptionPrediction> pred;
  ASSERT_TRUE(t.model().Predict({Frames()[0].rgb.data()}, &pred).ok());
  ASSERT_EQ(pred.size(), 1u);
  EXPECT_EQ(pred[0].labels.size(), size_t(kW * kH));
  EXPECT_EQ(pred[0].seg_labels.size(), size_t(kW * kH));
  for (uint8_t v : pred[0].seg_labels) EXPECT_TRUE(v <= 1 || v == kOutsideClassSet);
}

// The gradient of the detector's loss alone, on each of the two encoders' stems: (segmentation
// stem, detector stem), the norm of each, -1 where the net has no such parameter.
std::pair<double, double> DetectorGradientOnTheStems(const PerceptionNetConfig& config) {
  torch::manual_seed(1);
  PerceptionNet net(config);
  std::vector<const uint8_t*> rgb;
  std::vector<std::vector<SampleBox>> boxes;
  for (const auto& e : Examples()) {
    rgb.push_back(e.rgb.data());
    boxes.push_back(e.boxes);
  }
  const auto out = net->forward(ImagesToInput(rgb, kW, kH));
  DetectionLoss(out, MakeDetectionTargets(boxes, kW, kH)).backward();
  double seg = -1, det = -1;
  for (const auto& p : net->named_parameters()) {
    if (!p.value().grad().defined() &&
        (p.key() == "stem.0.weight" || p.key() == "detector_encoder.stem.0.weight")) {
      (p.key() == "stem.0.weight" ? seg : det) = 0;
      continue;
    }
    if (p.key() == "stem.0.weight") seg = p.value().grad().norm().item<double>();
    if (p.key() == "detector_encoder.stem.0.weight") det = p.value().grad().norm().item<double>();
  }
  return {seg, det};
}

TEST(PerceptionNet, HybridsDetectorLearnsOnAnEncoderOfItsOwn) {
  PerceptionNetConfig own = TinyConfig("hybrid");
  ASSERT_TRUE(own.detector_encoder) << "a new Hybrid net has a detector encoder";
  const auto [seg, det] = DetectorGradientOnTheStems(own);
  EXPECT_EQ(seg, 0) << "the detector's loss must not train the segmentation's encoder";
  EXPECT_GT(det, 0) << "the detector's loss must train its own encoder";

  // A model file written before the field existed shares one encoder, and loads as such.
  PerceptionNetConfig shared = own;
  shared.detector_encoder = false;
  auto json = nlohmann::json::parse(PerceptionConfigJson(shared));
  json.erase("detector_encoder");
  auto parsed = ParsePerceptionConfig(json.dump(), "old.ckpt");
  ASSERT_TRUE(parsed.ok()) << parsed.status().ToString();
  EXPECT_FALSE(parsed->detector_encoder);
  const auto [shared_seg, none] = DetectorGradientOnTheStems(*parsed);
  EXPECT_GT(shared_seg, 0);
  EXPECT_EQ(none, -1);
  EXPECT_GT(PerceptionNet(own)->ForwardFlops(), PerceptionNet(shared)->ForwardFlops());

  // A Standard net has no detector to give an encoder.
  PerceptionNetConfig standard = TinyConfig("standard");
  EXPECT_FALSE(standard.detector_encoder);
  standard.detector_encoder = true;
  EXPECT_FALSE(CheckPerceptionConfig(standard).ok());
}

TEST(PerceptionTrainer, SameSeedAndThreadsGiveTheSameWeights) {
  auto run = [](uint64_t seed) {
    auto t = PerceptionTrainer::Create(TinyConfig(), Options(6, seed), Examples());
    EXPECT_TRUE(t.ok());
    for (int it = 0; it < 6; ++it) (*t)->Step(it);
    return (*t)->WeightsBytes();
  };
  const std::string a = run(11), b = run(11), c = run(12);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
}

// Timing the phases (vabs bench perception) changes nothing in what is trained, and every
// phase of a Hybrid step is seen.
TEST(PerceptionTrainer, TimedStepsTrainTheSameWeights) {
  for (const std::string kind : {"standard", "hybrid"}) {
    PerceptionStepPhases phases;
    auto run = [&](PerceptionStepPhases* ph) {
      PerceptionTrainOptions o = Options(4);
      o.augment = true;
      o.micro_batch = 2;
      auto t = PerceptionTrainer::Create(TinyConfig(kind), o, Examples());
      EXPECT_TRUE(t.ok());
      for (int it = 0; it < 4; ++it) (*t)->Step(it, ph);
      return (*t)->WeightsBytes();
    };
    EXPECT_EQ(run(nullptr), run(&phases)) << kind;
    for (double s : {phases.augment_s, phases.assemble_s, phases.encode_s, phases.segment_s,
                     phases.seg_loss_s, phases.backward_s, phases.optimizer_s}) {
      EXPECT_GT(s, 0) << kind;
    }
    EXPECT_EQ(phases.detect_s > 0, kind == "hybrid");
    EXPECT_EQ(phases.det_loss_s > 0, kind == "hybrid");
    EXPECT_GT(phases.Total(), phases.backward_s);
  }
}

TEST(PerceptionTrainer, RejectsBadInput) {
  auto ex = Examples();
  ex[1].seg.pop_back();
  auto t = PerceptionTrainer::Create(TinyConfig(), Options(1), ex);
  ASSERT_FALSE(t.ok());
  EXPECT_NE(t.status().message().find("image 1"), std::string::npos) << t.status().ToString();
  EXPECT_FALSE(PerceptionTrainer::Create(TinyConfig(), Options(0), Examples()).ok());
}

class PerceptionModelFile : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("vabs_perception_test_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    path_ = (dir_ / "perception.ckpt").string();
    auto t = PerceptionTrainer::Create(TinyConfig("hybrid"), Options(3), Examples());
    ASSERT_TRUE(t.ok());
    trainer_ = std::move(t).value();
    for (int it = 0; it < 3; ++it) trainer_->Step(it);
    file_ = {kPerceptionModelKind, PerceptionConfigJson(trainer_->config()),
             trainer_->WeightsBytes()};
    ASSERT_TRUE(WriteCheckpoint(path_, file_).ok());
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Bytes() {
    std::ifstream in(path_, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  }
  void Overwrite(const std::string& bytes) {
    std::ofstream out(path_, std::ios::binary | std::ios::trunc);
    out << bytes;
  }

  fs::path dir_;
  std::string path_;
  std::unique_ptr<PerceptionTrainer> trainer_;
  CheckpointFile file_;
};

TEST_F(PerceptionModelFile, RoundTripsToTheSamePredictions) {
  auto model = PerceptionModel::Load(path_);
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  EXPECT_EQ((*model)->num_classes(), 6);
  EXPECT_EQ((*model)->width(), kW);
  EXPECT_EQ((*model)->height(), kH);
  EXPECT_EQ((*model)->kind(), "hybrid");
  std::vector<const uint8_t*> rgb;
  for (const auto& s : Frames()) rgb.push_back(s.rgb.data());
  std::vector<std::vector<uint8_t>> loaded, trained;
  ASSERT_TRUE((*model)->Abstract(rgb, &loaded).ok());
  ASSERT_TRUE(trainer_->model().Abstract(rgb, &trained).ok());
  EXPECT_EQ(loaded, trained);
  // One image at a time gives the batch's answer.
  std::vector<std::vector<uint8_t>> single;
  ASSERT_TRUE((*model)->Abstract({rgb[2]}, &single).ok());
  EXPECT_EQ(single[0], loaded[2]);
}

TEST(PerceptionNet, FoldedForInferenceIsTheSameFunction) {
  for (const std::string kind : {"standard", "hybrid"}) {
    SCOPED_TRACE(kind);
    PerceptionNetConfig c = TinyConfig(kind);
    c.blocks = {1, 1, 1, 1};  // a block in the stem too
    torch::manual_seed(9);
    PerceptionNet net(c);
    torch::NoGradGuard no_grad;
    testing::RandomiseBatchNorms(*net);  // folded, they must still give forward's function
    ToChannelsLast(*net);
    net->eval();
    const auto x = (torch::rand({3, 3, kH, kW}) - 0.5).contiguous(torch::MemoryFormat::ChannelsLast);
    const auto before = net->forward(x);
    net->FoldForInference();
    const auto after = net->forward(x);
    EXPECT_TRUE(torch::allclose(after.seg, before.seg, 1e-4, 1e-4));
    if (kind == "hybrid") {
      EXPECT_TRUE(torch::allclose(after.heat, before.heat, 1e-4, 1e-4));
      EXPECT_TRUE(torch::allclose(after.size, before.size, 1e-4, 1e-4));
      EXPECT_TRUE(torch::allclose(after.offset, before.offset, 1e-4, 1e-4));
    }
    EXPECT_FALSE(torch::equal(after.seg, before.seg)) << "the folded net did not run";
    // One image alone gives what it gives in the batch, to the bit.
    EXPECT_TRUE(torch::equal(net->forward(x.slice(0, 1, 2)).seg, after.seg.slice(0, 1, 2)));
  }
}

TEST_F(PerceptionModelFile, LoadForDrivingAgreesWithLoad) {
  auto model = PerceptionModel::Load(path_);
  auto driving = PerceptionModel::LoadForDriving(path_);
  ASSERT_TRUE(model.ok() && driving.ok());
  std::vector<const uint8_t*> rgb;
  for (const auto& s : Frames()) rgb.push_back(s.rgb.data());
  std::vector<std::vector<uint8_t>> a, b;
  ASSERT_TRUE((*model)->Abstract(rgb, &a).ok());
  ASSERT_TRUE((*driving)->Abstract(rgb, &b).ok());
  ASSERT_EQ(a.size(), b.size());
  size_t same = 0, all = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    for (size_t p = 0; p < a[i].size(); ++p) same += a[i][p] == b[i][p];
    all += a[i].size();
  }
  EXPECT_GE(static_cast<double>(same) / all, 0.999) << same << " of " << all << " pixels";
}

TEST_F(PerceptionModelFile, DamageIsCorruptionNamingThePath) {
  const std::string good = Bytes();
  for (size_t at : {size_t(3), good.size() / 2, good.size() - 1}) {
    std::string bad = good;
    bad[at] ^= 0x20;
    Overwrite(bad);
    auto m = PerceptionModel::Load(path_);
    ASSERT_FALSE(m.ok()) << "flipped byte " << at;
    EXPECT_EQ(m.status().code(), StatusCode::kCorruption);
    EXPECT_NE(m.status().message().find(path_), std::string::npos) << m.status().ToString();
  }
  Overwrite(good.substr(0, good.size() - 100));
  EXPECT_EQ(PerceptionModel::Load(path_).status().code(), StatusCode::kCorruption);
  fs::remove(path_);
  EXPECT_EQ(PerceptionModel::Load(path_).status().code(), StatusCode::kNotFound);
}

TEST_F(PerceptionModelFile, BadConfigOrWeightsAreCorruption) {
  CheckpointFile f = file_;
  f.config_json = R"({"kind": "standard"})";
  ASSERT_TRUE(WriteCheckpoint(path_, f).ok());
  auto m = PerceptionModel::Load(path_);
  EXPECT_EQ(m.status().code(), StatusCode::kCorruption);
  EXPECT_NE(m.status().message().find(path_), std::string::npos);
  f = file_;
  f.payload = "not a torch archive";
  ASSERT_TRUE(WriteCheckpoint(path_, f).ok());
  EXPECT_EQ(PerceptionModel::Load(path_).status().code(), StatusCode::kCorruption);
  f = file_;
  f.kind = "cilrs";
  ASSERT_TRUE(WriteCheckpoint(path_, f).ok());
  EXPECT_EQ(PerceptionModel::Load(path_).status().code(), StatusCode::kCorruption);
}

TEST(HybridPainting, PedestrianOverVehicleOverLights) {
  constexpr int w = 10, h = 4;
  std::vector<uint8_t> labels(w * h, 0);  // road everywhere
  std::vector<Detection> dets = {
      {3, 0.9f, 2, 0, 4, 4},   // pedestrian, listed first
      {2, 0.8f, 0, 0, 6, 4},   // vehicle behind it
      {5, 0.7f, 5, 0, 8, 2},   // red light overlapping the vehicle
      {4, 0.2f, 8, 0, 10, 4},  // green light below the threshold: not painted
  };
  PaintDetections(dets, 0.3f, w, h, labels.data());
  auto at = [&](int x, int y) { return int(labels[y * w + x]); };
  EXPECT_EQ(at(3, 1), 3);  // pedestrian on top of the vehicle
  EXPECT_EQ(at(0, 3), 2);
  EXPECT_EQ(at(5, 0), 2);  // vehicle over the red light
  EXPECT_EQ(at(6, 0), 5);
  EXPECT_EQ(at(6, 3), 0);
  EXPECT_EQ(at(9, 0), 0);  // below threshold
}

TEST(PerceptionMetrics, IoUAndAveragePrecisionByHand) {
  ConfusionMatrix cm(2);
  const uint8_t truth[] = {0, 0, 1, 1, 255, 255};
  const uint8_t pred[] = {0, 1, 1, 1, 0, 255};
  cm.Add(truth, pred, 6);
  EXPECT_DOUBLE_EQ(cm.IoU(0), 1.0 / 3);  // TP 1, FN 1, FP 1
  EXPECT_DOUBLE_EQ(cm.IoU(1), 2.0 / 3);  // TP 2, FP 1
  EXPECT_DOUBLE_EQ(cm.IoUOf({0, 1}), 4.0 / 5);
  EXPECT_DOUBLE_EQ(cm.MeanIoU(), 0.5);

  const std::vector<TruthBox> truth_boxes = {
      {0, 0, 0, 10, 10, false}, {1, 0, 0, 10, 10, false}, {1, 50, 50, 52, 52, true}};
  // Perfect detections: AP 1; a detection of the ignored box changes nothing.
  EXPECT_DOUBLE_EQ(
      AveragePrecision(
          {{0, 0.9f, 0, 0, 10, 10}, {1, 0.8f, 1, 0, 10, 10}, {1, 0.95f, 50, 50, 52, 52}},
          truth_boxes, 0.5),
      1.0);
  // A false positive scoring highest, then both hits: precision 1/2 then 2/3 at recall 1/2, 1.
  EXPECT_NEAR(AveragePrecision(
                  {{0, 0.99f, 30, 30, 40, 40}, {0, 0.9f, 0, 0, 10, 10}, {1, 0.8f, 0, 0, 10, 10}},
                  truth_boxes, 0.5),
              2.0 / 3, 1e-9);
  // Half the boxes found.
  EXPECT_DOUBLE_EQ(AveragePrecision({{0, 0.9f, 0, 0, 10, 10}}, truth_boxes, 0.5), 0.5);
  EXPECT_TRUE(std::isnan(AveragePrecision({}, {}, 0.5)));
}

}  // namespace
}  // namespace vabs::jobs
