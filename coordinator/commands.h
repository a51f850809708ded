// Subcommands of the vabs binary owned by coordinator/: study orchestration
#pragma once

namespace vabs::coordinator {

// `vabs local ...`: returns the process exit code (0 ok, 2 bad usage or input, 1 failure).
int RunLocalCommand(int argc, char** argv);
// `vabs coordinator ...`: returns the process exit code (0 ok, 2 bad usage or input, 1 failure).
int RunCoordinatorCommand(int argc, char** argv);
// `vabs status ...`: returns the process exit code (0 ok, 2 bad usage or input, 1 failure).
int RunStatusCommand(int argc, char** argv);
// `vabs retry DB [--stage S] [--job KEY] [--json]`: failed jobs back to pending.
int RunRetryCommand(int argc, char** argv);
// `vabs plan STUDY [--from DB] [--json]`: jobs per kind and estimated CPU hours.
int RunPlanCommand(int argc, char** argv);
// `vabs keygen ...`: returns the process exit code (0 ok, 2 bad usage or input, 1 failure).
int RunKeygenCommand(int argc, char** argv);

}  // namespace vabs::coordinator
