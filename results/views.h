// The study file's derived objects: the statistics views and the rows of t_quantiles. They are
// defined once, here, and brought up to date after the migrations (results/db.h) whenever a
// file's copy differs, so that changing a view never means copying it into a new migration.
// Plain SQL plus sqrt(), so the sqlite3 shell can query them too; rates are percentages; std is
// the sample std (n - 1). docs/schema.md documents them.
#pragma once

#include <string>
#include <vector>

#include "shared/status.h"

namespace vabs::results {

class Db;

struct View {
  const char* name;
  const char* sql;  // the CREATE VIEW statement, as sqlite_master keeps it
};

// In dependency order: a view reads only the tables and the views before it.
const std::vector<View>& Views();

// Recreates every view if any of the file's differs from Views() (or is missing), and rewrites
// t_quantiles if its rows differ from StudentT975Table() (results/statistics.h), in one
// transaction; does nothing (writes nothing) when the file is up to date. Writers only.
Status SyncDerivedObjects(Db& db);

}  // namespace vabs::results
