// The exit code of a `vabs` command that ends with a Status (docs/cli.md, "Exit codes").
#pragma once

#include "shared/status.h"

namespace vabs {

// 0 when ok, 2 for a bad usage or input the user can fix on the command line (InvalidArgument,
// NotFound), 1 for any other failure.
inline int ExitCodeOf(const Status& status) {
  if (status.ok()) return 0;
  const bool usage =
      status.code() == StatusCode::kInvalidArgument || status.code() == StatusCode::kNotFound;
  return usage ? 2 : 1;
}

}  // namespace vabs
