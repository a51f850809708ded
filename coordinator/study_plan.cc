// Study spec -> job DAG: the expansion of a validated spec's grid into jobs (validation is in
// study_validate.cc).
#include "coordinator/study_plan.h"

#include <algorithm>
#include <set>
#include <utility>

#include "shared/job_key.h"
#include "shared/job_kinds.h"
#include "shared/rng.h"

namespace vabs::coordinator {

bool NeedsPerception(const proto::Variant& v) { return v.has_standard() || v.has_hybrid(); }

proto::PolicySpec PolicyOf(const proto::StudySpec& spec, const proto::Variant& v) {
  proto::PolicySpec policy = spec.policy();
  policy.MergeFrom(v.policy());
  return policy;
}

namespace {

// The variant as its jobs carry it: without its policy { }, which reaches train_policy merged
// into the study's. So a job's key names what it runs, not where the spec wrote it: the same
// option set study-wide or per variant trains the same policies, and a variant's policy
// options leave its perception net and its abstraction where they were.
proto::Variant AsJobsCarryIt(const proto::Variant& v) {
  proto::Variant bare = v;
  bare.clear_policy();
  return bare;
}

const char* DensityName(proto::Density d) {
  switch (d) {
    case proto::EMPTY:
      return "empty";
    case proto::REGULAR:
      return "regular";
    case proto::DENSE:
      return "dense";
    default:
      return "unspecified";
  }
}

// Builds the DAG; `Add` finalizes each job as it is made so dependents can name its key.
class Planner {
 public:
  explicit Planner(const proto::StudySpec& spec) : spec_(spec) {}

  std::vector<proto::JobSpec> Run() {
    const auto& c = spec_.collect();
    const int width = c.image_width() > 0 ? c.image_width() : 200;
    const int height = c.image_height() > 0 ? c.image_height() : 88;
    auto collect = [&](const char* stage, int frames, bool perception) {
      proto::JobSpec job;
      job.set_kind(proto::COLLECT);
      auto* p = job.mutable_collect();
      p->set_town(c.town());
      *p->mutable_weathers() = c.weathers();
      p->set_frames(frames);
      p->set_perception(perception);
      p->set_image_width(width);
      p->set_image_height(height);
      p->set_reckless_share(c.reckless_share());
      job.mutable_labels()->set_stage(stage);
      job.mutable_labels()->set_town(c.town());
      return Add(std::move(job), DeriveSeed(spec_.seed(), HashName(stage)));
    };
    const std::string control = collect("collect_control", c.control_frames(), false);
    std::string perception_set;
    for (const auto& v : spec_.variant()) {
      if (NeedsPerception(v) && perception_set.empty()) {
        perception_set = collect("collect_perception", c.perception_images(), true);
      }
    }

    for (const auto& v : spec_.variant()) {
      // The paper trains perception once per variant; all training seeds share it.
      std::string abstraction = control;
      std::vector<std::string> abstract_inputs = {control};
      if (NeedsPerception(v)) {
        proto::JobSpec job;
        job.set_kind(proto::TRAIN_PERCEPTION);
        const uint64_t seed = DeriveSeed(spec_.seed(), HashName("train_perception/" + v.name()));
        *job.mutable_train_perception()->mutable_variant() = AsJobsCarryIt(v);
        *job.mutable_train_perception()->mutable_perception() = spec_.perception();
        job.mutable_train_perception()->set_training_seed(seed);
        job.add_input_keys(perception_set);
        SetLabels(&job, "train_perception", v.name());
        abstract_inputs.push_back(Add(std::move(job), seed));
        perception_models_.push_back({v, abstract_inputs.back()});
      }
      if (!v.has_rgb()) {
        proto::JobSpec job;
        job.set_kind(proto::ABSTRACT);
        *job.mutable_abstract()->mutable_variant() = AsJobsCarryIt(v);
        if (NeedsPerception(v)) {
          job.mutable_abstract()->set_photometric(spec_.perception().augment_control());
        }
        for (const auto& k : abstract_inputs) job.add_input_keys(k);
        SetLabels(&job, "abstract", v.name());
        abstraction =
            Add(std::move(job), DeriveSeed(spec_.seed(), HashName("abstract/" + v.name())));
      }
      for (uint64_t training_seed : TrainingSeeds(spec_)) {
        PlanSeed(v, training_seed, abstraction);
      }
    }
    if (spec_.evaluate().cross_perception()) AddCrossPerception();
    return std::move(jobs_);
  }

  // The key of the job whose output a variant's policies train on (its abstraction, or the
  // control set for rgb), found in a plan made by Run.
  static std::string PolicyInputOf(const std::vector<proto::JobSpec>& plan,
                                   const std::string& variant) {
    for (const auto& job : plan) {
      if (job.labels().stage() == "train_policy" && job.labels().variant() == variant &&
          job.input_keys_size() == 1) {
        return job.input_keys(0);
      }
    }
    return "";
  }

  // One training seed of a variant: its train_policy job and its evaluations.
  void PlanSeed(const proto::Variant& v, uint64_t training_seed, const std::string& abstraction) {
    {
      {
        proto::JobSpec job;
        job.set_kind(proto::TRAIN_POLICY);
        *job.mutable_train_policy()->mutable_variant() = AsJobsCarryIt(v);
        *job.mutable_train_policy()->mutable_policy() = PolicyOf(spec_, v);
        job.mutable_train_policy()->set_training_seed(training_seed);
        job.add_input_keys(abstraction);
        SetLabels(&job, "train_policy", v.name());
        job.mutable_labels()->set_training_seed(training_seed);
        job.mutable_labels()->set_has_training_seed(true);
        // Same training seed => same initialisation and minibatch order in every variant.
        const std::string policy =
            Add(std::move(job),
                DeriveSeed(DeriveSeed(spec_.seed(), HashName("train_policy")), training_seed));
        AddEvaluations(v, training_seed, policy);
        if (v.has_privileged()) privileged_policies_.push_back({v, training_seed, policy});
      }
    }
  }

  std::vector<proto::JobSpec> TakeJobs() { return std::move(jobs_); }

 private:
  struct PerceptionModel {
    proto::Variant variant;
    std::string key;  // its train_perception job
  };
  struct PrivilegedPolicy {
    proto::Variant variant;
    uint64_t training_seed;
    std::string key;  // its train_policy job
  };

  // Every privileged policy on every perception variant of its class set (a Hybrid's is SIX):
  // the test split, the cross-perception densities, labelled "<policy> on <perception>".
  void AddCrossPerception() {
    const auto& e = spec_.evaluate();
    std::vector<int> densities(e.cross_perception_densities().begin(),
                               e.cross_perception_densities().end());
    if (densities.empty()) densities.push_back(proto::EMPTY);
    for (const PrivilegedPolicy& p : privileged_policies_) {
      for (const PerceptionModel& m : perception_models_) {
        if (PerceptionClasses(m.variant) != p.variant.privileged().classes()) continue;
        const std::string label = p.variant.name() + " on " + m.variant.name();
        AddEvaluations(p.variant, p.training_seed, p.key, {m.variant.name(), m.key, label},
                       densities, /*test_only=*/true);
      }
    }
  }

  static proto::ClassSet PerceptionClasses(const proto::Variant& v) {
    return v.has_hybrid() ? proto::SIX : v.standard().classes();
  }

  struct CrossPerception {
    std::string variant;  // the perception's variant
    std::string key;      // its train_perception job
    std::string label;    // the rows' variant label
  };

  void AddEvaluations(const proto::Variant& v, uint64_t training_seed, const std::string& policy) {
    std::vector<int> densities(spec_.densities().begin(), spec_.densities().end());
    AddEvaluations(v, training_seed, policy, {}, densities, /*test_only=*/false);
  }

  void AddEvaluations(const proto::Variant& v, uint64_t training_seed, const std::string& policy,
                      const CrossPerception& cross, const std::vector<int>& densities,
                      bool test_only) {
    const auto& e = spec_.evaluate();
    std::vector<std::pair<std::string, std::vector<int>>> splits = {
        {"test", {e.weathers().begin(), e.weathers().end()}}};
    if (!e.train_weathers().empty() && !test_only) {
      splits.push_back({"train", {e.train_weathers().begin(), e.train_weathers().end()}});
    }
    for (const auto& [split, weathers] : splits) {
      for (int d : densities) {
        const auto density = static_cast<proto::Density>(d);
        for (int rep = 0; rep < e.repetitions(); ++rep) {
          proto::JobSpec job;
          job.set_kind(proto::EVALUATE);
          auto* p = job.mutable_evaluate();
          p->set_town(e.town());
          for (int w : weathers) p->add_weathers(w);
          p->set_weather_split(split);
          p->set_density(density);
          p->set_routes(e.routes());
          p->set_repetition(rep);
          p->set_reckless_share(e.reckless_share());
          job.add_input_keys(policy);
          if (!cross.key.empty()) {
            p->set_perception_variant(cross.variant);
            job.add_input_keys(cross.key);
          }
          SetLabels(&job, "evaluate", cross.label.empty() ? v.name() : cross.label);
          auto* l = job.mutable_labels();
          l->set_training_seed(training_seed);
          l->set_has_training_seed(true);
          l->set_density(density);
          l->set_repetition(rep);
          l->set_town(e.town());
          l->set_weather_split(split);
          // Evaluation seeds are shared by all variants and training seeds: paired comparisons.
          const uint64_t seed =
              DeriveSeed(DeriveSeed(spec_.seed(), HashName("evaluate/" + e.town() + "/" + split +
                                                           "/" + DensityName(density))),
                         static_cast<uint64_t>(rep));
          Add(std::move(job), seed);
        }
      }
    }
  }

  static void SetLabels(proto::JobSpec* job, const char* stage, const std::string& variant) {
    job->mutable_labels()->set_stage(stage);
    job->mutable_labels()->set_variant(variant);
  }

  std::string Add(proto::JobSpec job, uint64_t seed) {
    job.set_seed(seed);
    if (spec_.compute_threads() > 1) job.set_compute_threads(spec_.compute_threads());
    if (spec_.has_synthetic()) Substitute(&job);
    FinalizeJobSpec(&job);
    VABS_CHECK(keys_.insert(job.key()).second);  // two grid cells with one key: a planner bug
    jobs_.push_back(std::move(job));
    return jobs_.back().key();
  }

  void Substitute(proto::JobSpec* job) const {
    const auto& syn = spec_.synthetic();
    // The test kind's params cannot hold the real ones, so the real job's key salts the seed:
    // distinct real jobs stay distinct keys.
    proto::JobSpec real = *job;
    FinalizeJobSpec(&real);
    job->set_seed(DeriveSeed(job->seed(), HashName(real.key())));
    const auto& fail = syn.fail_stages();
    if (std::find(fail.begin(), fail.end(), job->labels().stage()) != fail.end()) {
      job->set_kind(proto::FAIL);
      job->mutable_fail()->set_message("synthetic failure of stage " + job->labels().stage());
      return;
    }
    job->set_kind(syn.kind());
    switch (syn.kind()) {
      case proto::SLEEP:
        job->mutable_sleep()->set_ms(syn.sleep_ms());
        break;
      case proto::HASH_CHAIN:
        job->mutable_hash_chain()->set_iterations(syn.iterations());
        break;
      default:
        job->mutable_noop();
        break;
    }
  }

  const proto::StudySpec& spec_;
  std::vector<proto::JobSpec> jobs_;
  std::set<std::string> keys_;
  std::vector<PerceptionModel> perception_models_;
  std::vector<PrivilegedPolicy> privileged_policies_;
};

}  // namespace

const std::vector<std::string>& StageNames() {
  static const std::vector<std::string> kStages = {"collect_control",  "collect_perception",
                                                   "train_perception", "abstract",
                                                   "train_policy",     "evaluate"};
  return kStages;
}

std::vector<proto::JobSpec> PlanStudy(const proto::StudySpec& spec) { return Planner(spec).Run(); }

std::vector<uint64_t> TrainingSeeds(const proto::StudySpec& spec) {
  std::vector<uint64_t> seeds(spec.training_seeds().begin(), spec.training_seeds().end());
  if (seeds.empty() && spec.has_seeds()) {
    for (int i = 1; i <= spec.seeds().min(); ++i) seeds.push_back(static_cast<uint64_t>(i));
  }
  return seeds;
}

uint64_t AddedTrainingSeed(const proto::StudySpec& spec, int k) {
  uint64_t largest = 0;
  for (uint64_t s : TrainingSeeds(spec)) largest = std::max(largest, s);
  return largest + static_cast<uint64_t>(k);
}

std::string PolicyInputKey(const std::vector<proto::JobSpec>& plan, const std::string& variant) {
  return Planner::PolicyInputOf(plan, variant);
}

std::vector<proto::JobSpec> PlanSeed(const proto::StudySpec& spec, const std::string& variant,
                                     uint64_t training_seed, const std::string& policy_input) {
  Planner planner(spec);
  for (const auto& v : spec.variant()) {
    if (v.name() == variant) planner.PlanSeed(v, training_seed, policy_input);
  }
  return planner.TakeJobs();
}

Status CheckRunnable(const std::vector<proto::JobSpec>& jobs, const std::string& source_name) {
  for (const auto& job : jobs) {
    if (job.kind() == proto::JOB_KIND_UNSPECIFIED) {
      return Status::InvalidArgument(source_name + ": a job of stage " + job.labels().stage() +
                                     " has no kind (a planner bug)");
    }
  }
  return Status::Ok();
}

std::vector<proto::JobSpec> NoopPlan(int64_t n, uint64_t seed) {
  std::vector<proto::JobSpec> jobs;
  jobs.reserve(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    proto::JobSpec job;
    job.set_kind(proto::NOOP);
    job.mutable_noop();
    job.set_seed(DeriveSeed(seed, static_cast<uint64_t>(i)));
    job.mutable_labels()->set_stage("noop");
    FinalizeJobSpec(&job);
    jobs.push_back(std::move(job));
  }
  return jobs;
}

}  // namespace vabs::coordinator
