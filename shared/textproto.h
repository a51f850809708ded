// Loading protobuf text files (study specs, configs) with errors a person can act on.
#pragma once

#include <string>

#include <google/protobuf/message.h>

#include "shared/status.h"

namespace vabs {

// Parses `text` into `message`. `source_name` is used in error messages, which read
// "study.textproto:12:3: unknown field "seeds_" in vabs.proto.StudySpec; did you mean
// "seed"?". Returns InvalidArgument on any syntax or schema error.
Status ParseTextProto(const std::string& text, const std::string& source_name,
                      google::protobuf::Message* message);

// Reads and parses a file. NotFound if it cannot be read.
Status LoadTextProto(const std::string& path, google::protobuf::Message* message);

// Reads a whole file into a string.
Result<std::string> ReadFile(const std::string& path);
// Writes atomically: to `path + ".tmp.<pid>"`, fsync, rename.
Status WriteFileAtomic(const std::string& path, const std::string& contents);

}  // namespace vabs
