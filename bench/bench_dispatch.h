// `vabs bench dispatch`: N noop jobs through the real coordinator (SQLite state, a separate
// process) and real or simulated workers, beside the same count through GNU parallel.
#pragma once

namespace vabs::bench {

// Prints one JSON line: jobs_per_s, peak_rss_mb (the coordinator's), parallel_jobs_per_s and
// their ratio. Returns the process exit code.
int RunBenchDispatch(int argc, char** argv);

}  // namespace vabs::bench
