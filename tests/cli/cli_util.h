// The vabs binary as a user meets it, for the CLI tests: run `vabs ARGS...` to its end and
// check the words of its output.
#pragma once

#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <vector>

#include "tests/e2e/process.h"

namespace vabs::testing {

struct Ran {
  int rc = -1;
  std::string out, err;
};

// Runs `vabs ARGS...` to its end.
inline Ran Vabs(const TempDir& dir, const std::vector<std::string>& args,
                std::chrono::milliseconds timeout = std::chrono::seconds(60)) {
  static int n = 0;
  const std::string out = dir / ("run" + std::to_string(n++) + ".out");
  Process p(args, out);
  Ran r;
  r.rc = p.Wait(timeout);
  r.out = p.out();
  r.err = p.err();
  return r;
}

inline bool Has(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

#define EXPECT_HAS(text, part) \
  EXPECT_TRUE(Has(text, part)) << "missing \"" << (part) << "\" in:\n" << (text)
#define EXPECT_LACKS(text, part) \
  EXPECT_FALSE(Has(text, part)) << "unexpected \"" << (part) << "\" in:\n" << (text)

}  // namespace vabs::testing
