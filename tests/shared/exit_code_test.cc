// The exit code a command's Status gives (docs/cli.md, "Exit codes").
#include "shared/exit_code.h"

#include <gtest/gtest.h>

namespace vabs {
namespace {

TEST(ExitCode, UsageErrorsAreTwoOtherFailuresOne) {
  EXPECT_EQ(ExitCodeOf(Status::Ok()), 0);
  EXPECT_EQ(ExitCodeOf(Status::InvalidArgument("--seed")), 2);
  EXPECT_EQ(ExitCodeOf(Status::NotFound("spec.textproto")), 2);
  for (const Status& s : {Status::Internal("x"), Status::Unavailable("x"), Status::Corruption("x"),
                          Status::FailedPrecondition("x"), Status::AlreadyExists("x")}) {
    EXPECT_EQ(ExitCodeOf(s), 1) << s.ToString();
  }
}

}  // namespace
}  // namespace vabs
