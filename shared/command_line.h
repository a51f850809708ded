// Parsing a command's flags with CLI11, with the exit codes of docs/cli.md.
#pragma once

#include <CLI/CLI.hpp>

namespace vabs {

// Parses argv into `app`. Returns -1 to go on, or the exit code to end with: 0 after --help
// (CLI11 printed it), 2 for a usage error (CLI11 printed it), never CLI11's own codes.
inline int ParseCommandLine(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  return -1;
}

}  // namespace vabs
