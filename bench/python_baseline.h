// Running a PyTorch baseline script beside a C++ benchmark (`vabs bench train`, `vabs bench
// perception`): the script is found beside the source tree of this binary, run by an
// interpreter with Debian's python3-torch (the same libtorch), and prints one JSON line last.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "shared/status.h"

namespace vabs::bench {

// bench/<name> beside the source tree of this binary (build/cli/vabs → ../../bench), else in
// the working directory; "" when neither exists.
std::string FindBenchScript(const std::string& name);

// The string as one single-quoted shell word.
std::string ShellQuote(const std::string& s);

// Runs `python script args...` with `threads` OpenMP threads and OpenBLAS at one thread, plus
// `env` (NAME=value each) in its environment; the last line of its stdout that starts with '{'
// parsed as JSON. FailedPrecondition naming python3-torch when the script fails.
Result<nlohmann::json> RunPythonBaseline(const std::string& python, const std::string& script,
                                         const std::vector<std::string>& args, int threads,
                                         const std::vector<std::string>& env = {});

// glibc's malloc settings of a vabs process that runs torch (jobs' KeepTensorMemoryInProcess),
// as environment variables: a baseline run with them measures the code, not the allocator.
std::vector<std::string> TensorAllocatorEnv();

}  // namespace vabs::bench
