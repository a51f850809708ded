// The config block of a policy model file (JSON in the checkpoint envelope). Internal to jobs/.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "jobs/models/cilrs.h"
#include "jobs/policy.h"

namespace vabs::jobs {

inline constexpr char kPolicyModelKind[] = "cilrs";

struct PolicyConfig {
  CilrsConfig net;
  PolicyAbstraction abstraction;
  nlohmann::json training = nlohmann::json::object();  // seeds, iterations, losses (free form)
};

std::string PolicyConfigJson(const PolicyConfig& c);
// Corruption naming `source` on a malformed or inconsistent config.
Status ParsePolicyConfig(const std::string& json_text, const std::string& source,
                         PolicyConfig* out);

}  // namespace vabs::jobs
