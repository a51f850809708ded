// SQLite wrapper and migrations.
#include "results/db.h"

#include <sqlite3.h>

#include "results/schema.h"
#include "results/views.h"

namespace vabs::results {
namespace {

// A full disk names the file and the fix: the message alone ("database or disk is full")
// names neither.
std::string FullDiskHint(sqlite3* db) {
  if (db == nullptr || sqlite3_errcode(db) != SQLITE_FULL) return "";
  const char* file = sqlite3_db_filename(db, "main");
  return std::string(" (") + (file && *file ? file : "the study file") +
         ": free space on its disk; the study resumes from the file)";
}

Status SqlError(sqlite3* db, const std::string& what) {
  return Status::Internal(what + ": " + (db ? sqlite3_errmsg(db) : "sqlite error") +
                          FullDiskHint(db));
}

}  // namespace

Statement::Statement(Statement&& other) noexcept : db_(other.db_), stmt_(other.stmt_) {
  other.stmt_ = nullptr;
}

Statement& Statement::operator=(Statement&& other) noexcept {
  if (this != &other) {
    if (stmt_) sqlite3_finalize(stmt_);
    db_ = other.db_;
    stmt_ = other.stmt_;
    other.stmt_ = nullptr;
  }
  return *this;
}

Statement::~Statement() {
  if (stmt_) sqlite3_finalize(stmt_);
}

Statement& Statement::Bind(int index, int64_t value) {
  sqlite3_bind_int64(stmt_, index, value);
  return *this;
}
Statement& Statement::Bind(int index, double value) {
  sqlite3_bind_double(stmt_, index, value);
  return *this;
}
Statement& Statement::Bind(int index, const std::string& value) {
  sqlite3_bind_text(stmt_, index, value.data(), static_cast<int>(value.size()), SQLITE_TRANSIENT);
  return *this;
}
Statement& Statement::BindBlob(int index, const std::string& bytes) {
  sqlite3_bind_blob(stmt_, index, bytes.data(), static_cast<int>(bytes.size()), SQLITE_TRANSIENT);
  return *this;
}
Statement& Statement::BindNull(int index) {
  sqlite3_bind_null(stmt_, index);
  return *this;
}

Result<bool> Statement::Step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  return SqlError(db_, std::string("step \"") + sqlite3_sql(stmt_) + "\"");
}

Status Statement::Run() {
  while (true) {
    auto r = Step();
    if (!r.ok()) {
      Reset();
      return r.status();
    }
    if (!*r) break;
  }
  Reset();
  return Status::Ok();
}

void Statement::Reset() {
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

int64_t Statement::ColumnInt(int col) const { return sqlite3_column_int64(stmt_, col); }
double Statement::ColumnDouble(int col) const { return sqlite3_column_double(stmt_, col); }
std::string Statement::ColumnText(int col) const {
  const auto* p = sqlite3_column_text(stmt_, col);
  return p ? std::string(reinterpret_cast<const char*>(p), sqlite3_column_bytes(stmt_, col)) : "";
}
std::string Statement::ColumnBlob(int col) const {
  const void* p = sqlite3_column_blob(stmt_, col);
  return p ? std::string(static_cast<const char*>(p), sqlite3_column_bytes(stmt_, col)) : "";
}
bool Statement::ColumnIsNull(int col) const {
  return sqlite3_column_type(stmt_, col) == SQLITE_NULL;
}
int Statement::ColumnCount() const { return sqlite3_column_count(stmt_); }
std::string Statement::ColumnName(int col) const { return sqlite3_column_name(stmt_, col); }

Result<std::unique_ptr<Db>> Db::Open(const std::string& path, const OpenOptions& options) {
  sqlite3* raw = nullptr;
  int flags = SQLITE_OPEN_NOMUTEX;
  if (options.read_only) {
    flags |= SQLITE_OPEN_READONLY;
  } else {
    flags |= SQLITE_OPEN_READWRITE;
    if (options.create) flags |= SQLITE_OPEN_CREATE;
  }
  const int rc = sqlite3_open_v2(path.c_str(), &raw, flags, nullptr);
  if (rc != SQLITE_OK) {
    std::string msg = raw ? sqlite3_errmsg(raw) : "out of memory";
    sqlite3_close(raw);
    if (options.read_only || !options.create) {
      return Status::NotFound(path + ": cannot open study database (" + msg +
                              "); check the path");
    }
    return Status::Unavailable(path + ": cannot open study database (" + msg + ")");
  }
  std::unique_ptr<Db> db(new Db(raw, path));
  sqlite3_busy_timeout(raw, options.busy_timeout_ms);
  sqlite3_extended_result_codes(raw, 1);
  // What kind of file is it? SQLite reads the header lazily: the first query tells.
  auto tables = db->QueryInt("SELECT count(*) FROM sqlite_master");
  if (!tables.ok()) {
    if ((sqlite3_errcode(raw) & 0xff) == SQLITE_NOTADB) {
      return Status::FailedPrecondition(path +
                                        " is not a vabs study file (not SQLite); check the path");
    }
    return tables.status().WithContext(path);
  }
  VABS_ASSIGN_OR_RETURN(const int found_version, SchemaVersion(*db));
  if (found_version == 0 && *tables > 0) {
    // Another program's database: never add vabs's tables to it, never read it as a study.
    return Status::FailedPrecondition(
        path + " is not a vabs study file: it is an SQLite database of another program (" +
        std::to_string(*tables) + " tables or indexes, no vabs schema_version table); " +
        (options.read_only ? std::string("check the path")
                           : std::string("give --db a new file name")));
  }
  if (options.read_only && found_version == 0) {
    return Status::FailedPrecondition(path +
                                      " is not a vabs study file yet: it has no tables (an empty "
                                      "file, or a coordinator is just creating it)");
  }
  if (!options.read_only) {
    VABS_RETURN_IF_ERROR(db->Exec("PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL;"
                                  " PRAGMA foreign_keys=ON;"));
    if (options.migrate) VABS_RETURN_IF_ERROR(Migrate(*db).WithContext(path));
  } else {
    // A reader must not see a schema it does not understand.
    auto version = SchemaVersion(*db);
    if (!version.ok()) return version.status().WithContext(path);
    if (*version > kSchemaVersion) {
      return Status::FailedPrecondition(
          path + ": schema version " + std::to_string(*version) + " is newer than this vabs (" +
          std::to_string(kSchemaVersion) + "); use a newer vabs build");
    }
  }
  return db;
}

Db::~Db() { sqlite3_close_v2(db_); }

Status Db::Exec(const std::string& sql) {
  char* err = nullptr;
  const int rc = sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err);
  if (rc != SQLITE_OK) {
    std::string msg = err ? err : sqlite3_errmsg(db_);
    sqlite3_free(err);
    return Status::Internal("sql \"" + sql.substr(0, 80) + "\": " + msg + FullDiskHint(db_));
  }
  return Status::Ok();
}

Result<Statement> Db::Prepare(const std::string& sql) {
  sqlite3_stmt* stmt = nullptr;
  if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &stmt, nullptr) != SQLITE_OK) {
    return SqlError(db_, "prepare \"" + sql.substr(0, 120) + "\"");
  }
  return Statement(db_, stmt);
}

Result<int64_t> Db::QueryInt(const std::string& sql) {
  VABS_ASSIGN_OR_RETURN(Statement st, Prepare(sql));
  VABS_ASSIGN_OR_RETURN(bool row, st.Step());
  if (!row) return Status::NotFound("no row for \"" + sql + "\"");
  return st.ColumnInt(0);
}

Status Db::Begin() { return Exec("BEGIN IMMEDIATE"); }
Status Db::Commit() { return Exec("COMMIT"); }
Status Db::Rollback() { return Exec("ROLLBACK"); }
int64_t Db::LastInsertRowId() const { return sqlite3_last_insert_rowid(db_); }
int Db::Changes() const { return sqlite3_changes(db_); }

Result<int> SchemaVersion(Db& db) {
  auto exists = db.QueryInt(
      "SELECT count(*) FROM sqlite_master WHERE type='table' AND name='schema_version'");
  if (!exists.ok()) return exists.status();
  if (*exists == 0) return 0;
  auto v = db.QueryInt("SELECT coalesce(max(version), 0) FROM schema_version");
  if (!v.ok()) return v.status();
  return static_cast<int>(*v);
}

Status Migrate(Db& db) {
  VABS_ASSIGN_OR_RETURN(int current, SchemaVersion(db));
  if (current > kSchemaVersion) {
    return Status::FailedPrecondition("schema version " + std::to_string(current) +
                                      " is newer than this vabs (" +
                                      std::to_string(kSchemaVersion) +
                                      "); use a newer vabs build");
  }
  const auto& migrations = Migrations();
  VABS_CHECK(static_cast<int>(migrations.size()) == kSchemaVersion);
  for (int v = current + 1; v <= kSchemaVersion; ++v) {
    VABS_RETURN_IF_ERROR(db.Begin());
    Status s = db.Exec(migrations[v - 1]);
    if (s.ok()) {
      s = db.Exec("INSERT INTO schema_version(version, applied_at) VALUES (" +
                  std::to_string(v) + ", strftime('%Y-%m-%dT%H:%M:%fZ','now'))");
    }
    if (!s.ok()) {
      (void)db.Rollback();
      return s.WithContext("migration to schema version " + std::to_string(v));
    }
    VABS_RETURN_IF_ERROR(db.Commit());
  }
  return SyncDerivedObjects(db);
}

}  // namespace vabs::results
