// Text-format parsing with file:line:col errors and "did you mean" hints for field names.
#include "shared/textproto.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <regex>
#include <sstream>
#include <vector>

#include <google/protobuf/descriptor.h>
#include <google/protobuf/io/tokenizer.h>
#include <google/protobuf/text_format.h>

namespace vabs {
namespace {

size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<size_t> prev(b.size() + 1), cur(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t sub = prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1);
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, sub});
    }
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

// Finds the message type named in protobuf's error text anywhere in the root's tree.
const google::protobuf::Descriptor* FindType(const google::protobuf::Descriptor* root,
                                             const std::string& full_name) {
  if (root->full_name() == full_name) return root;
  return root->file()->pool()->FindMessageTypeByName(full_name);
}

class Collector : public google::protobuf::io::ErrorCollector {
 public:
  Collector(std::string source, const google::protobuf::Descriptor* root)
      : source_(std::move(source)), root_(root) {}

  void AddError(int line, google::protobuf::io::ColumnNumber column,
                const std::string& message) override {
    Add(line, column, message);
  }
  void AddWarning(int line, google::protobuf::io::ColumnNumber column,
                  const std::string& message) override {}

  const std::vector<std::string>& errors() const { return errors_; }

 private:
  void Add(int line, int column, const std::string& message) {
    std::ostringstream out;
    // protobuf: Message type "vabs.proto.StudySpec" has no field named "seeds_".
    static const std::regex kUnknown(
        R"(Message type \"([A-Za-z0-9_.]+)\" has no field named \"([A-Za-z0-9_]+)\")");
    std::smatch m;
    if (std::regex_search(message, m, kUnknown)) {
      const auto* type = FindType(root_, m[1].str());
      const std::string field = m[2].str();
      // protobuf reports the column after the name; point at its start instead.
      const int start = std::max(0, column - static_cast<int>(field.size()));
      out << source_ << ":" << (line + 1) << ":" << (start + 1) << ": unknown field \"" << field
          << "\" in " << m[1].str();
      if (type != nullptr) {
        std::string best;
        size_t best_d = 1000;
        for (int i = 0; i < type->field_count(); ++i) {
          const std::string& name = type->field(i)->name();
          const size_t d = EditDistance(field, name);
          if (d < best_d) {
            best_d = d;
            best = name;
          }
        }
        if (!best.empty() && best_d <= std::max<size_t>(2, field.size() / 3)) {
          out << "; did you mean \"" << best << "\"?";
        } else {
          out << "; the fields of " << type->name() << " are:";
          for (int i = 0; i < type->field_count(); ++i) out << " " << type->field(i)->name();
        }
      }
    } else {
      out << source_ << ":" << (line + 1) << ":" << (column + 1) << ": " << message;
    }
    errors_.push_back(out.str());
  }

  std::string source_;
  const google::protobuf::Descriptor* root_;
  std::vector<std::string> errors_;
};

}  // namespace

Status ParseTextProto(const std::string& text, const std::string& source_name,
                      google::protobuf::Message* message) {
  Collector collector(source_name, message->GetDescriptor());
  google::protobuf::TextFormat::Parser parser;
  parser.RecordErrorsTo(&collector);
  if (!parser.ParseFromString(text, message)) {
    std::string all;
    for (const auto& e : collector.errors()) {
      if (!all.empty()) all += "\n";
      all += e;
    }
    if (all.empty()) all = source_name + ": could not parse as " + message->GetTypeName();
    return Status::InvalidArgument(all);
  }
  return Status::Ok();
}

Result<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound(path + ": cannot open file (does it exist and is it readable?)");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Status LoadTextProto(const std::string& path, google::protobuf::Message* message) {
  VABS_ASSIGN_OR_RETURN(std::string text, ReadFile(path));
  return ParseTextProto(text, path, message);
}

Status WriteFileAtomic(const std::string& path, const std::string& contents) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return Status::Unavailable(tmp + ": cannot create file");
  size_t done = 0;
  while (done < contents.size()) {
    const ssize_t n = ::write(fd, contents.data() + done, contents.size() - done);
    if (n <= 0) {
      const int err = n < 0 ? errno : ENOSPC;
      ::close(fd);
      ::unlink(tmp.c_str());
      const bool full = err == ENOSPC || err == EFBIG || err == EDQUOT;
      return Status::Unavailable(path + ": write failed (" + std::strerror(err) + ")" +
                                 (full ? "; the disk is full: free space on it and run again"
                                       : ""));
    }
    done += static_cast<size_t>(n);
  }
  ::fsync(fd);
  ::close(fd);
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    ::unlink(tmp.c_str());
    return Status::Unavailable(path + ": rename failed");
  }
  return Status::Ok();
}

}  // namespace vabs
