// `vabs sim render` and `vabs sim video`, implemented by the renderer (sim/render_commands.cc).
#pragma once

namespace vabs::sim {

// Return the process exit code (0 ok, 2 bad usage or input, 1 failure).
int RunSimRenderCommand(int argc, char** argv);
int RunSimVideoCommand(int argc, char** argv);

}  // namespace vabs::sim
