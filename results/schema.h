// The study file's schema as an ordered list of migrations; migration i (0-based) brings the
// file from version i to i + 1. Never edit a released migration: append a new one and bump
// kSchemaVersion in results/db.h. docs/schema.md documents the tables.
#pragma once

#include <string>
#include <vector>

namespace vabs::results {

const std::vector<std::string>& Migrations();

}  // namespace vabs::results
