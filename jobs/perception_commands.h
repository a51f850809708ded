// `vabs perception show`: what a trained perception model sees — held-out frames as
// RGB | ground truth | the model's abstraction, in one PNG.
#pragma once

namespace vabs::jobs {

int RunPerceptionCommand(int argc, char** argv);

}  // namespace vabs::jobs
