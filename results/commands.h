// Subcommands of the vabs binary owned by results/: reports, the dashboard and the annotation cost
#pragma once

namespace vabs::results {

// `vabs report ...`: returns the process exit code (0 ok, 2 bad usage or input, 1 failure).
int RunReportCommand(int argc, char** argv);
// `vabs dashboard ...`: returns the process exit code (0 ok, 2 bad usage or input, 1 failure).
int RunDashboardCommand(int argc, char** argv);
// `vabs cost STUDY [--json]`: Table I for a study spec's variants and the paper's rows.
// Returns the process exit code (0 ok, 2 bad usage or input).
int RunCostCommand(int argc, char** argv);
// `vabs models DB [--store DIR] [--json]`: every trained model of a study file (variant,
// training seed, the path of its file in the store). Returns the process exit code (0 ok, 2 bad
// usage or input, 1 failure).
int RunModelsCommand(int argc, char** argv);
// `vabs export DB --episodes|--seeds [--csv|--json]`: tidy rows (one episode, or one model and
// condition, per row, with study and variant columns). Returns the process exit code.
int RunExportCommand(int argc, char** argv);

}  // namespace vabs::results
