// Study spec validation with source locations: every problem of a spec named by
// file:line:col and field (the Locator), and protobuf's parse errors explained.
#include <google/protobuf/text_format.h>

#include <algorithm>
#include <cctype>
#include <functional>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <tuple>
#include <utility>

#include "coordinator/study_plan.h"
#include "shared/textproto.h"

namespace vabs::coordinator {
namespace {

using google::protobuf::Descriptor;
using google::protobuf::FieldDescriptor;
using google::protobuf::TextFormat;

// A path from StudySpec down to a field: {{"variant", 2}, {"name", -1}}.
using FieldPath = std::vector<std::pair<std::string, int>>;

// Line starts of a text, to turn (line, column) into offsets and back.
class TextIndex {
 public:
  explicit TextIndex(const std::string& text) : text_(text) {
    starts_.push_back(0);
    for (size_t i = 0; i < text.size(); ++i) {
      if (text[i] == '\n') starts_.push_back(i + 1);
    }
  }
  const std::string& text() const { return text_; }
  size_t Offset(int line, int col) const {
    if (line < 0 || static_cast<size_t>(line) >= starts_.size()) return text_.size();
    return std::min(text_.size(), starts_[line] + static_cast<size_t>(std::max(0, col)));
  }
  std::pair<int, int> LineCol(size_t offset) const {
    const auto it = std::upper_bound(starts_.begin(), starts_.end(), offset);
    const size_t line = static_cast<size_t>(it - starts_.begin()) - 1;
    return {static_cast<int>(line), static_cast<int>(offset - starts_[line])};
  }

 private:
  const std::string& text_;
  std::vector<size_t> starts_;
};

// Skips blanks and # comments from `i`.
size_t SkipBlank(const std::string& t, size_t i) {
  while (i < t.size()) {
    if (std::isspace(static_cast<unsigned char>(t[i]))) {
      ++i;
    } else if (t[i] == '#') {
      while (i < t.size() && t[i] != '\n') ++i;
    } else {
      break;
    }
  }
  return i;
}

// The offsets of the values written by one occurrence of a repeated scalar field that starts
// at `at` ("name: 3" gives one, "name: [1, 2, 3]" three).
std::vector<size_t> ValuesOfOccurrence(const std::string& t, size_t at) {
  size_t i = at;
  while (i < t.size() && (std::isalnum(static_cast<unsigned char>(t[i])) || t[i] == '_')) ++i;
  i = SkipBlank(t, i);
  if (i < t.size() && t[i] == ':') i = SkipBlank(t, i + 1);
  if (i >= t.size() || t[i] != '[') return {i};
  std::vector<size_t> values;
  i = SkipBlank(t, i + 1);
  while (i < t.size() && t[i] != ']') {
    values.push_back(i);
    char quote = 0;
    while (i < t.size() && (quote != 0 || (t[i] != ',' && t[i] != ']'))) {
      if (quote == 0 && (t[i] == '"' || t[i] == '\'')) {
        quote = t[i];
      } else if (quote != 0 && t[i] == '\\') {
        ++i;
      } else if (t[i] == quote) {
        quote = 0;
      }
      ++i;
    }
    if (i < t.size() && t[i] == ',') i = SkipBlank(t, i + 1);
  }
  return values;
}

// Turns field paths into "file:line:col: variant[2].name" using the parser's location tree.
// The parser records one location per written field, so the element `index` of a list
// `[a, b, c]` is found by reading the text at that location.
class Locator {
 public:
  Locator(std::string source, const TextIndex& text, const TextFormat::ParseInfoTree* tree)
      : source_(std::move(source)), text_(text), tree_(tree) {}

  std::string At(const FieldPath& path) const {
    std::string name;
    for (const auto& [field, index] : path) {
      if (!name.empty()) name += ".";
      name += field;
      if (index >= 0) name += "[" + std::to_string(index) + "]";
    }
    // Walk down as far as the text goes; report the deepest location found.
    const Descriptor* type = proto::StudySpec::descriptor();
    const TextFormat::ParseInfoTree* tree = tree_;
    int line = -1, col = -1;
    for (size_t i = 0; i < path.size() && tree != nullptr && type != nullptr; ++i) {
      const FieldDescriptor* f = type->FindFieldByName(path[i].first);
      if (f == nullptr) break;
      if (f->is_repeated() && f->type() != FieldDescriptor::TYPE_MESSAGE) {
        if (const auto at = ScalarElement(*tree, f, std::max(0, path[i].second)); at.first >= 0) {
          std::tie(line, col) = at;
        }
        break;
      }
      const int index = f->is_repeated() ? std::max(0, path[i].second) : -1;
      const auto loc = tree->GetLocation(f, index);
      if (loc.line >= 0) {
        line = loc.line;
        col = loc.column;
      }
      if (f->type() != FieldDescriptor::TYPE_MESSAGE) break;
      tree = tree->GetTreeForNested(f, index);
      type = f->message_type();
    }
    std::string where = source_;
    if (line >= 0) where += ":" + std::to_string(line + 1) + ":" + std::to_string(col + 1);
    return where + ": field " + name;
  }

 private:
  // (line, col) of value `index` of a repeated scalar field, over all its occurrences; the
  // field's first occurrence if the text cannot be followed.
  std::pair<int, int> ScalarElement(const TextFormat::ParseInfoTree& tree, const FieldDescriptor* f,
                                    int index) const {
    const auto first = tree.GetLocation(f, 0);
    int seen = 0;
    for (int k = 0;; ++k) {
      const auto loc = tree.GetLocation(f, k);
      if (loc.line < 0) break;
      for (size_t at : ValuesOfOccurrence(text_.text(), text_.Offset(loc.line, loc.column))) {
        if (seen++ == index) return text_.LineCol(at);
      }
    }
    return {first.line, first.column};
  }

  std::string source_;
  const TextIndex& text_;
  const TextFormat::ParseInfoTree* tree_;
};

class Validator {
 public:
  explicit Validator(const Locator& at) : at_(at) {}

  void Require(bool ok, const FieldPath& path, const std::string& problem) {
    if (!ok) errors_.push_back(at_.At(path) + ": " + problem);
  }
  Status ToStatus() const {
    if (errors_.empty()) return Status::Ok();
    std::string all;
    for (const auto& e : errors_) all += (all.empty() ? "" : "\n") + e;
    return Status::InvalidArgument(all);
  }

 private:
  const Locator& at_;
  std::vector<std::string> errors_;
};

// The towns the simulator has.
bool IsTown(const std::string& town) { return town == "Town01" || town == "Town02"; }

void ValidateWeathers(Validator& v, const google::protobuf::RepeatedField<int32_t>& weathers,
                      const std::string& parent, const std::string& field, bool required) {
  v.Require(!required || !weathers.empty(), {{parent, -1}, {field, -1}},
            "is empty; list at least one CARLA weather id (0..14)");
  std::set<int> seen;
  for (int i = 0; i < weathers.size(); ++i) {
    v.Require(weathers[i] >= 0 && weathers[i] <= 14, {{parent, -1}, {field, i}},
              "weather " + std::to_string(weathers[i]) + " is not a CARLA weather id (0..14)");
    v.Require(
        seen.insert(weathers[i]).second, {{parent, -1}, {field, i}},
        "weather " + std::to_string(weathers[i]) + " is listed twice; list each weather once");
  }
}

// evaluate { cross_perception } needs a privileged variant and a perception variant of the same
// class set (a Hybrid's is SIX), and densities from the study's.
void ValidateCrossPerception(Validator& v, const proto::StudySpec& s) {
  const auto& e = s.evaluate();
  v.Require(e.cross_perception() || e.cross_perception_densities().empty(),
            {{"evaluate", -1}, {"cross_perception_densities", -1}},
            "is set without cross_perception: true; add it or drop the densities");
  if (!e.cross_perception()) return;
  bool pair = false;
  for (const auto& p : s.variant()) {
    if (!p.has_privileged()) continue;
    for (const auto& m : s.variant()) {
      const proto::ClassSet c = m.has_hybrid() ? proto::SIX
                                : m.has_standard() ? m.standard().classes()
                                                   : proto::CLASS_SET_UNSPECIFIED;
      pair = pair || c == p.privileged().classes();
    }
  }
  v.Require(pair, {{"evaluate", -1}, {"cross_perception", -1}},
            "needs a privileged variant and a standard or hybrid variant of the same class set "
            "(a hybrid's is SIX), e.g. privileged { classes: SIX } with hybrid {}");
  for (int i = 0; i < e.cross_perception_densities_size(); ++i) {
    const int d = e.cross_perception_densities(i);
    v.Require(std::find(s.densities().begin(), s.densities().end(), d) != s.densities().end(),
              {{"evaluate", -1}, {"cross_perception_densities", i}},
              "must be one of the study's densities");
  }
}

// One side of collect's image: 0 (the CILRS crop's size) or kMinImageSide..max. The policy
// network's stem and four stride-2 stages need at least 16 pixels a side (jobs/models/cilrs.cc).
constexpr int kMinImageSide = 16;
void ValidateImageSide(Validator& v, int value, const char* field, int default_px, int max_px) {
  const std::string allowed = "use 0 (" + std::to_string(default_px) + ") or " +
                              std::to_string(kMinImageSide) + ".." + std::to_string(max_px);
  if (value > 0 && value < kMinImageSide) {
    v.Require(false, {{"collect", -1}, {field, -1}},
              std::to_string(value) + " is too small: the policy network needs at least " +
                  std::to_string(kMinImageSide) + "×" + std::to_string(kMinImageSide) +
                  " pixels; " + allowed);
    return;
  }
  v.Require(value >= 0 && value <= max_px, {{"collect", -1}, {field, -1}},
            std::to_string(value) + " is out of range; " + allowed);
}

// collect { }: the training town, its weathers, frames and image size.
void ValidateCollect(Validator& v, const proto::StudySpec& s) {
  v.Require(s.has_collect(), {{"collect", -1}}, "is missing; add collect { town: \"Town01\" ... }");
  v.Require(IsTown(s.collect().town()), {{"collect", -1}, {"town", -1}},
            "\"" + s.collect().town() + "\" is not a town; use Town01 or Town02");
  ValidateWeathers(v, s.collect().weathers(), "collect", "weathers", true);
  v.Require(s.collect().control_frames() > 0, {{"collect", -1}, {"control_frames", -1}},
            "must be > 0");
  ValidateImageSide(v, s.collect().image_width(), "image_width", 200, 800);
  ValidateImageSide(v, s.collect().image_height(), "image_height", 88, 600);
}

// evaluate { }: the test town, its weathers (none seen in training), routes and repetitions.
void ValidateEvaluate(Validator& v, const proto::StudySpec& s) {
  v.Require(s.has_evaluate(), {{"evaluate", -1}},
            "is missing; add evaluate { town: \"Town02\" ... }");
  v.Require(IsTown(s.evaluate().town()), {{"evaluate", -1}, {"town", -1}},
            "\"" + s.evaluate().town() + "\" is not a town; use Town01 or Town02");
  ValidateWeathers(v, s.evaluate().weathers(), "evaluate", "weathers", true);
  const std::set<int> train(s.collect().weathers().begin(), s.collect().weathers().end());
  for (int i = 0; i < s.evaluate().weathers_size(); ++i) {
    const int w = s.evaluate().weathers(i);
    v.Require(train.count(w) == 0, {{"evaluate", -1}, {"weathers", i}},
              "weather " + std::to_string(w) +
                  " is a training weather (collect.weathers); a test weather must be unseen in "
                  "training: use one of 0..14 outside collect.weathers (NoCrash: 10, 14), or "
                  "list it in evaluate.train_weathers");
  }
  ValidateWeathers(v, s.evaluate().train_weathers(), "evaluate", "train_weathers", false);
  v.Require(s.evaluate().routes() > 0 && s.evaluate().routes() <= 25,
            {{"evaluate", -1}, {"routes", -1}}, "must be in 1..25 (NoCrash has 25 routes)");
  v.Require(s.evaluate().repetitions() >= 1, {{"evaluate", -1}, {"repetitions", -1}},
            "must be >= 1");
}

// The reckless share of the traffic, in collect { } and evaluate { }.
void ValidateRecklessShares(Validator& v, const proto::StudySpec& s) {
  v.Require(s.collect().reckless_share() >= 0 && s.collect().reckless_share() <= 1,
            {{"collect", -1}, {"reckless_share", -1}},
            "must be in [0, 1] (0: traffic obeys the lights)");
  v.Require(s.evaluate().reckless_share() >= 0 && s.evaluate().reckless_share() <= 1,
            {{"evaluate", -1}, {"reckless_share", -1}},
            "must be in [0, 1] (0: traffic obeys the lights)");
}

// densities: at least one, each known and listed once.
void ValidateDensities(Validator& v, const proto::StudySpec& s) {
  v.Require(!s.densities().empty(), {{"densities", -1}},
            "is empty; use e.g. [EMPTY, REGULAR, DENSE]");
  std::set<int> densities;
  for (int i = 0; i < s.densities_size(); ++i) {
    const auto d = s.densities(i);
    v.Require(d == proto::EMPTY || d == proto::REGULAR || d == proto::DENSE, {{"densities", i}},
              "unknown density; use EMPTY, REGULAR or DENSE");
    v.Require(densities.insert(d).second, {{"densities", i}},
              std::string("density ") + proto::Density_Name(d) +
                  " is listed twice; list each density once");
  }
}

// training_seeds and seeds { } (adaptive seeds): some seeds, each listed once.
void ValidateSeeds(Validator& v, const proto::StudySpec& s) {
  v.Require(!s.training_seeds().empty() || s.has_seeds(), {{"training_seeds", -1}},
            "is empty; list the training seeds, e.g. [1, 2, 3], or ask for adaptive seeds "
            "with seeds { min: 3 max: 10 ci95_below: 5.0 }");
  if (s.has_seeds()) {
    const auto& a = s.seeds();
    v.Require(a.min() >= 2, {{"seeds", -1}, {"min", -1}},
              "must be >= 2: a 95 % interval across training seeds needs two of them");
    v.Require(a.max() >= a.min() && a.max() <= 100, {{"seeds", -1}, {"max", -1}},
              "must be in seeds.min..100");
    v.Require(a.ci95_below() > 0 && a.ci95_below() <= 100, {{"seeds", -1}, {"ci95_below", -1}},
              "must be in (0, 100]: the target half-width of the 95 % interval of the success "
              "rate, in percentage points");
    v.Require(s.training_seeds().empty() || s.training_seeds_size() == a.min(),
              {{"training_seeds", -1}},
              "lists " + std::to_string(s.training_seeds_size()) + " seeds but seeds.min is " +
                  std::to_string(a.min()) +
                  "; with adaptive seeds list the first seeds.min seeds, or none (1, 2, ...)");
  }
  std::set<uint64_t> seeds;
  for (int i = 0; i < s.training_seeds_size(); ++i) {
    v.Require(seeds.insert(s.training_seeds(i)).second, {{"training_seeds", i}},
              "seed " + std::to_string(s.training_seeds(i)) +
                  " is listed twice; list each training seed once");
  }
}

// Where a policy option is written: the study's policy { } gives a path for each field; a
// variant's gives one for the fields its own policy { } sets, none for those it takes from
// the study (checked there already).
using PolicyFieldPath = std::function<std::optional<FieldPath>(const std::string& field)>;

// A policy { }: the backbone and the training's numbers. For a variant, `p` is the policy its
// policies train with (the study's, with the variant's fields over it), so that a rule between
// two fields holds of what trains; a check is reported where one of its fields is written.
void ValidatePolicy(Validator& v, const proto::PolicySpec& p, const PolicyFieldPath& at) {
  auto require = [&](bool ok, const std::vector<std::string>& fields, const std::string& problem) {
    for (const auto& field : fields) {
      if (auto path = at(field)) {
        v.Require(ok, *path, problem);
        return;
      }
    }
  };
  static const std::set<std::string> kBackbones = {"", "resnet_small", "resnet18", "resnet34"};
  require(kBackbones.count(p.backbone()) > 0, {"backbone"},
          "\"" + p.backbone() +
              "\" is not a backbone; use resnet_small (the default), resnet18 or resnet34");
  require(p.iterations() > 0, {"iterations"}, "must be > 0");
  require(p.batch() > 0, {"batch"}, "must be > 0");
  require(p.learning_rate() >= 0, {"learning_rate"}, "must be >= 0");
  require(p.brake_loss_weight() >= 0 && p.brake_loss_weight() <= 1, {"brake_loss_weight"},
          "must be in [0, 1] (0: CILRS's 0.05)");
  require(p.brake_oversample() >= 0 && p.brake_oversample() <= 100, {"brake_oversample"},
          "must be in [0, 100] (0 or 1: uniform draws)");
  for (const auto& [value, field] : {std::pair{p.throttle_quantile(), "throttle_quantile"},
                                     std::pair{p.brake_quantile(), "brake_quantile"},
                                     std::pair{p.target_speed_quantile(),
                                               "target_speed_quantile"}}) {
    require(value >= 0 && value < 1, {field}, "must be in (0, 1) (0: the median, CILRS's L1)");
  }
  require(p.quantile_min_speed_mps() >= 0 && p.quantile_min_speed_mps() <= 20,
          {"quantile_min_speed_mps"}, "must be in [0, 20] m/s (0: 0.5)");
  require(p.speed_control_stop_mps() >= 0 && p.speed_control_stop_mps() <= 10,
          {"speed_control_stop_mps"}, "must be in [0, 10] m/s (0: none)");
  require(p.speed_control_stop_mps() == 0 || p.speed_control(),
          {"speed_control_stop_mps", "speed_control"},
          "is for the target speed of speed_control: set speed_control: true or remove it");
  require(p.target_speed_quantile() == 0 || p.speed_control(),
          {"target_speed_quantile", "speed_control"},
          "is for the target speed of speed_control: set speed_control: true or remove it");
}

void ValidatePolicy(Validator& v, const proto::StudySpec& s) {
  ValidatePolicy(v, s.policy(), [](const std::string& field) -> std::optional<FieldPath> {
    return FieldPath{{"policy", -1}, {field, -1}};
  });
}

// variant[i].policy { }: the fields it sets, checked in the policy they make.
void ValidateVariantPolicy(Validator& v, const proto::StudySpec& s, int i) {
  const auto& own = s.variant(i).policy();
  const auto* reflection = own.GetReflection();
  ValidatePolicy(v, PolicyOf(s, s.variant(i)),
                 [&](const std::string& field) -> std::optional<FieldPath> {
                   const auto* f = own.GetDescriptor()->FindFieldByName(field);
                   if (f == nullptr || !reflection->HasField(own, f)) return std::nullopt;
                   return FieldPath{{"variant", i}, {"policy", -1}, {field, -1}};
                 });
}

// variant[i]: its name (new to `names`) and its abstraction's fields.
void ValidateVariant(Validator& v, const proto::StudySpec& s, int i,
                     std::set<std::string>& names) {
  static const std::regex kVariantName("[a-z0-9_]+");
  const auto& var = s.variant(i);
  v.Require(std::regex_match(var.name(), kVariantName), {{"variant", i}, {"name", -1}},
            "\"" + var.name() + "\" must be non-empty [a-z0-9_]+");
  v.Require(names.insert(var.name()).second, {{"variant", i}, {"name", -1}},
            "\"" + var.name() + "\" is used by two variants; names must be unique");
  v.Require(var.abstraction_case() != proto::Variant::ABSTRACTION_NOT_SET, {{"variant", i}},
            "has no abstraction; add one of rgb {}, privileged {}, standard {}, hybrid {}");
  if (var.has_privileged()) {
    v.Require(var.privileged().classes() != proto::CLASS_SET_UNSPECIFIED,
              {{"variant", i}, {"privileged", -1}, {"classes", -1}},
              "is missing; use FIVE, SIX, SEVEN or FOURTEEN");
  }
  if (var.has_standard()) {
    v.Require(var.standard().classes() != proto::CLASS_SET_UNSPECIFIED,
              {{"variant", i}, {"standard", -1}, {"classes", -1}},
              "is missing; use FIVE, SIX, SEVEN or FOURTEEN");
    v.Require(var.standard().labelled_images() > 0 &&
                  var.standard().labelled_images() <= s.collect().perception_images(),
              {{"variant", i}, {"standard", -1}, {"labelled_images", -1}},
              "must be in 1..collect.perception_images");
  }
  if (var.has_hybrid()) {
    v.Require(var.hybrid().labelled_images() > 0 &&
                  var.hybrid().labelled_images() <= s.collect().perception_images(),
              {{"variant", i}, {"hybrid", -1}, {"labelled_images", -1}},
              "must be in 1..collect.perception_images");
    v.Require(var.hybrid().label_error_px() >= 0,
              {{"variant", i}, {"hybrid", -1}, {"label_error_px", -1}}, "must be >= 0");
  }
}

// The variants, and what a variant that trains perception needs of collect { } and
// perception { }.
void ValidateVariants(Validator& v, const proto::StudySpec& s) {
  v.Require(s.variant_size() > 0, {{"variant", -1}},
            "no variant; add variant { name: \"rgb\" rgb {} }");
  std::set<std::string> names;
  bool perception = false;
  for (int i = 0; i < s.variant_size(); ++i) {
    ValidateVariant(v, s, i, names);
    ValidateVariantPolicy(v, s, i);
    perception = perception || NeedsPerception(s.variant(i));
  }
  if (perception) {
    v.Require(s.collect().perception_images() > 0, {{"collect", -1}, {"perception_images", -1}},
              "must be > 0: a standard or hybrid variant trains perception on these images");
    v.Require(s.perception().iterations() > 0, {{"perception", -1}, {"iterations", -1}},
              "must be > 0: a standard or hybrid variant trains perception");
  }
}

// synthetic { }: the kind that stands in for every job, and the stages made to fail.
void ValidateSynthetic(Validator& v, const proto::StudySpec& s) {
  if (!s.has_synthetic()) return;
  const auto& syn = s.synthetic();
  v.Require(
      syn.kind() == proto::NOOP || syn.kind() == proto::SLEEP || syn.kind() == proto::HASH_CHAIN,
      {{"synthetic", -1}, {"kind", -1}}, "must be NOOP, SLEEP or HASH_CHAIN");
  v.Require(syn.sleep_ms() >= 0, {{"synthetic", -1}, {"sleep_ms", -1}}, "must be >= 0");
  const auto& stages = StageNames();
  for (int i = 0; i < syn.fail_stages_size(); ++i) {
    v.Require(std::find(stages.begin(), stages.end(), syn.fail_stages(i)) != stages.end(),
              {{"synthetic", -1}, {"fail_stages", i}},
              "unknown stage \"" + syn.fail_stages(i) +
                  "\"; stages are collect_control, collect_perception, train_perception, "
                  "abstract, train_policy, evaluate, e.g. fail_stages: [\"evaluate\"]");
  }
}

// Every check of the spec, section by section; the problems are reported in this order.
Status Validate(const proto::StudySpec& s, const Locator& at) {
  Validator v(at);
  static const std::regex kStudyName("[a-z0-9_-]+");
  v.Require(std::regex_match(s.name(), kStudyName), {{"name", -1}},
            "\"" + s.name() + "\" must be non-empty [a-z0-9_-]+");
  ValidateCollect(v, s);
  ValidateEvaluate(v, s);
  ValidateRecklessShares(v, s);
  ValidateDensities(v, s);
  v.Require(s.compute_threads() >= 0 && s.compute_threads() <= 256, {{"compute_threads", -1}},
            "must be 0..256 (0 or 1: one thread per job)");
  ValidateSeeds(v, s);
  ValidatePolicy(v, s);
  ValidateVariants(v, s);
  ValidateCrossPerception(v, s);
  ValidateSynthetic(v, s);
  v.Require(s.retry().max_attempts() >= 0 && s.retry().max_attempts() <= 100,
            {{"retry", -1}, {"max_attempts", -1}}, "must be in 0..100 (0 = 3)");
  return v.ToStatus();
}

// The field whose value starts before `offset`: "training_seeds" for "training_seeds: [-1".
std::string FieldBefore(const std::string& text, size_t offset) {
  static const std::regex kField(R"(([A-Za-z_][A-Za-z0-9_]*)\s*:\s*(\[[^\]:]*)?$)");
  std::smatch m;
  const std::string head = text.substr(0, offset);
  if (std::regex_search(head, m, kField)) return m[1].str();
  return "";
}

// Finds an enum field by name anywhere under StudySpec.
const FieldDescriptor* FindEnumField(const Descriptor* type, const std::string& name,
                                     std::set<const Descriptor*>& seen) {
  if (!seen.insert(type).second) return nullptr;
  for (int i = 0; i < type->field_count(); ++i) {
    const FieldDescriptor* f = type->field(i);
    if (f->name() == name && f->type() == FieldDescriptor::TYPE_ENUM) return f;
    if (f->type() == FieldDescriptor::TYPE_MESSAGE) {
      if (const auto* found = FindEnumField(f->message_type(), name, seen)) return found;
    }
  }
  return nullptr;
}

// Protobuf's parse errors say what the tokenizer saw, not what the spec means: name the field
// of a negative unsigned number, and list the values of an enum field.
std::string ExplainParseErrors(const std::string& errors, const TextIndex& text) {
  static const std::regex kWhere(R"(^(.*):(\d+):(\d+): (.*)$)");
  static const std::regex kEnum(
      R"(Unknown enumeration value of \"([^\"]*)\" for field \"([A-Za-z0-9_]+)\")");
  std::istringstream in(errors);
  std::string line, out;
  while (std::getline(in, line)) {
    std::smatch m, e;
    if (std::regex_match(line, m, kWhere)) {
      const std::string what = m[4].str();
      const int row = std::stoi(m[2].str()) - 1, col = std::stoi(m[3].str()) - 1;
      const std::string prefix = m[1].str() + ":" + m[2].str() + ":" + m[3].str() + ": ";
      if (what.rfind("Expected integer, got: -", 0) == 0) {
        const std::string field = FieldBefore(text.text(), text.Offset(row, col));
        line = prefix + "field " + (field.empty() ? std::string("?") : field) +
               ": a negative number, but this field takes whole numbers >= 0";
      } else if (std::regex_search(what, e, kEnum)) {
        std::set<const Descriptor*> seen;
        const std::string value = e[1].str(), field = e[2].str();
        const FieldDescriptor* f = FindEnumField(proto::StudySpec::descriptor(), field, seen);
        line = prefix + "field " + field + ": \"" + value + "\" is not a valid value";
        if (f != nullptr) {
          std::vector<std::string> names;
          if (field == "kind") {
            names = {"NOOP", "SLEEP", "HASH_CHAIN"};  // the kinds `synthetic` can stand in with
          } else {
            for (int i = 0; i < f->enum_type()->value_count(); ++i) {
              const std::string& n = f->enum_type()->value(i)->name();
              if (n.find("UNSPECIFIED") == std::string::npos) names.push_back(n);
            }
          }
          line += "; use one of ";
          for (size_t i = 0; i < names.size(); ++i) line += (i ? ", " : "") + names[i];
          std::string upper = value;
          for (char& c : upper) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
          if (upper != value && std::find(names.begin(), names.end(), upper) != names.end()) {
            line += " (upper case: " + upper + ")";
          }
        }
      }
    }
    out += (out.empty() ? "" : "\n") + line;
  }
  return out;
}

}  // namespace

Result<proto::StudySpec> ParseStudySpec(const std::string& text, const std::string& source_name) {
  proto::StudySpec spec;
  const TextIndex index(text);
  // First pass: syntax and unknown fields, with "did you mean" hints.
  if (Status s = ParseTextProto(text, source_name, &spec); !s.ok()) {
    return Status::InvalidArgument(ExplainParseErrors(s.message(), index));
  }
  // Second pass only to learn where each field is written.
  TextFormat::ParseInfoTree tree;
  TextFormat::Parser parser;
  parser.WriteLocationsTo(&tree);
  proto::StudySpec located;
  VABS_CHECK(parser.ParseFromString(text, &located));
  VABS_RETURN_IF_ERROR(Validate(spec, Locator(source_name, index, &tree)));
  return spec;
}

Result<proto::StudySpec> LoadStudySpec(const std::string& path) {
  VABS_ASSIGN_OR_RETURN(std::string text, ReadFile(path));
  return ParseStudySpec(text, path);
}

}  // namespace vabs::coordinator
