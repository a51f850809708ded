// `vabs dataset stats DIR`: samples, episodes, speeds, stops, starts and commands of a dataset.
#pragma once

namespace vabs::jobs {

int RunDatasetCommand(int argc, char** argv);

}  // namespace vabs::jobs
