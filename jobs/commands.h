// `vabs drive`: watch a trained agent drive one NoCrash episode.
#pragma once

namespace vabs::jobs {

int RunDriveCommand(int argc, char** argv);

}  // namespace vabs::jobs
