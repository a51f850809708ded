// `vabs bench collect`: the real collect job (expert driving, three cameras, shards written)
// at two or more sizes, each in its own process so that its peak RSS is its own: a collect
// job's resident memory must stay flat as its frame count grows.
#pragma once

namespace vabs::bench {

// Prints one JSON line per size: {"bench":"collect","frames":…,"seconds":…,"frames_per_s":…,
// "peak_rss_mb":…,"bytes_per_frame":…,"raw_bytes_per_frame":…}, then a summary line with the
// RSS growth between the smallest and the largest size. Returns the process exit code.
int RunBenchCollect(int argc, char** argv);

}  // namespace vabs::bench
