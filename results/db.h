// A thin RAII wrapper over SQLite and the study file's schema migrations (docs/design.md).
// The coordinator is the only writer of a study file; readers (report, dashboard, status)
// open it read-only.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "shared/status.h"

struct sqlite3;
struct sqlite3_stmt;

namespace vabs::results {

// A prepared statement. Move-only; finalized on destruction. Not thread safe.
class Statement {
 public:
  Statement() = default;
  Statement(sqlite3* db, sqlite3_stmt* stmt) : db_(db), stmt_(stmt) {}
  Statement(Statement&& other) noexcept;
  Statement& operator=(Statement&& other) noexcept;
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  ~Statement();

  // Parameters are 1-based, as in sqlite3_bind_*.
  Statement& Bind(int index, int64_t value);
  Statement& Bind(int index, int value) { return Bind(index, static_cast<int64_t>(value)); }
  Statement& Bind(int index, uint64_t value) { return Bind(index, static_cast<int64_t>(value)); }
  Statement& Bind(int index, double value);
  Statement& Bind(int index, const std::string& value);
  Statement& Bind(int index, const char* value) { return Bind(index, std::string(value)); }
  Statement& BindBlob(int index, const std::string& bytes);
  Statement& BindNull(int index);

  // Steps once: true if a row is available, false when done, an error Status otherwise.
  Result<bool> Step();
  // Steps to completion, discarding rows (for INSERT/UPDATE).
  Status Run();
  void Reset();

  // Columns are 0-based.
  int64_t ColumnInt(int col) const;
  double ColumnDouble(int col) const;
  std::string ColumnText(int col) const;
  std::string ColumnBlob(int col) const;
  bool ColumnIsNull(int col) const;
  int ColumnCount() const;
  std::string ColumnName(int col) const;

 private:
  sqlite3* db_ = nullptr;
  sqlite3_stmt* stmt_ = nullptr;
};

struct OpenOptions {
  bool read_only = false;
  bool create = true;        // create the file if missing (ignored when read_only)
  bool migrate = true;       // bring the schema up to kSchemaVersion (writers only)
  int busy_timeout_ms = 5000;
};

// One connection. Move-only. Not thread safe: use one Db per thread.
class Db {
 public:
  // Opens `path`. Writers get WAL mode, foreign keys and migrations. A file whose schema is
  // newer than this binary is refused (FailedPrecondition, naming both versions).
  static Result<std::unique_ptr<Db>> Open(const std::string& path, const OpenOptions& options = {});
  ~Db();
  Db(const Db&) = delete;
  Db& operator=(const Db&) = delete;

  // Runs one or more statements without results.
  Status Exec(const std::string& sql);
  Result<Statement> Prepare(const std::string& sql);
  // Runs `sql` and returns the first column of the first row as an integer (or NotFound).
  Result<int64_t> QueryInt(const std::string& sql);

  Status Begin();      // BEGIN IMMEDIATE
  Status Commit();
  Status Rollback();

  int64_t LastInsertRowId() const;
  int Changes() const;
  const std::string& path() const { return path_; }
  sqlite3* raw() { return db_; }

 private:
  Db(sqlite3* db, std::string path) : db_(db), path_(std::move(path)) {}
  sqlite3* db_;
  std::string path_;
};

// The schema version this binary writes.
constexpr int kSchemaVersion = 7;

// Applies pending migrations in one transaction each. Called by Db::Open for writers.
Status Migrate(Db& db);
// The schema version recorded in the file (0 for an empty file).
Result<int> SchemaVersion(Db& db);

}  // namespace vabs::results
