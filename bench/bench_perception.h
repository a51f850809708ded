// `vabs bench perception`: training and inference throughput of the perception network.
#pragma once

namespace vabs::bench {

int RunBenchPerception(int argc, char** argv);

}  // namespace vabs::bench
