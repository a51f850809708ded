#include "bench/python_baseline.h"

#include <sys/wait.h>

#include <cstdio>
#include <filesystem>

#include "jobs/job.h"

namespace vabs::bench {

namespace fs = std::filesystem;

std::string FindBenchScript(const std::string& name) {
  std::error_code ec;
  fs::path dir = fs::read_symlink("/proc/self/exe", ec).parent_path();
  for (int up = 0; up < 5 && !dir.empty(); ++up, dir = dir.parent_path()) {
    if (fs::exists(dir / "bench" / name)) return (dir / "bench" / name).string();
    if (dir == dir.root_path()) break;
  }
  return fs::exists("bench/" + name) ? "bench/" + name : "";
}

std::string ShellQuote(const std::string& s) {
  std::string q = "'";
  for (char ch : s) q += ch == '\'' ? std::string("'\\''") : std::string(1, ch);
  return q + "'";
}

Result<nlohmann::json> RunPythonBaseline(const std::string& python, const std::string& script,
                                         const std::vector<std::string>& args, int threads,
                                         const std::vector<std::string>& env) {
  std::string cmd = "OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=" + std::to_string(threads);
  for (const std::string& e : env) {
    const size_t eq = e.find('=');  // the name stays bare: a quoted assignment is a command
    cmd += " " + e.substr(0, eq) + "=" + ShellQuote(eq == std::string::npos ? "" : e.substr(eq + 1));
  }
  cmd += " " + ShellQuote(python) + " " + ShellQuote(script);
  for (const std::string& a : args) cmd += " " + ShellQuote(a);
  FILE* pipe = popen(cmd.c_str(), "r");
  if (pipe == nullptr) return Status::Unavailable("cannot run " + python);
  std::string out;
  char buf[4096];
  while (size_t n = fread(buf, 1, sizeof buf, pipe)) out.append(buf, n);
  const int rc = pclose(pipe);
  const size_t line = out.rfind('{');
  if (rc != 0 || line == std::string::npos) {
    return Status::FailedPrecondition(
        python + " " + script + " failed (exit " + std::to_string(WEXITSTATUS(rc)) +
        "); it needs Debian's python3-torch (apt-get install python3-torch) — or pass "
        "--python with an interpreter that has torch 1.13");
  }
  try {
    return nlohmann::json::parse(out.substr(line));
  } catch (const std::exception& e) {
    return Status::Internal(script + " printed no JSON result: " + e.what());
  }
}

std::vector<std::string> TensorAllocatorEnv() {
  return {"MALLOC_MMAP_THRESHOLD_=" + std::to_string(jobs::kTensorMmapThreshold),
          "MALLOC_TRIM_THRESHOLD_=" + std::to_string(jobs::kTensorTrimThreshold),
          "MALLOC_TOP_PAD_=" + std::to_string(jobs::kTensorTopPad)};
}

}  // namespace vabs::bench
