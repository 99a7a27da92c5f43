// A thin RAII layer over SQLite (after COLMAP's database_sqlite.cc): a Statement prepared where
// it is used and finalized by its destructor (a loop binds, steps and resets one Statement; the
// prepare costs microseconds against the work each of ours does), a throwing check that names
// the call site, a transaction guard.
//
// Who opens a transaction: whoever defines the unit that must be all or nothing. A stage opens
// one per sequence (the rows it writes and the digest that marks it done); a db function opens
// its own only for a change that is whole by itself (a decision, a merge, an audit draw) and
// says so. Functions that write rows as part of a larger unit run inside the caller's
// transaction and never open one: SQLite transactions do not nest, so a second BEGIN throws.
#pragma once

#include <sqlite3.h>

#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

namespace covlm::db {

struct SqliteError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

[[noreturn]] void throw_sqlite(sqlite3* db, int rc, const char* what, const char* file, int line);
#define COVLM_SQLITE_CALL(handle_, expr)                                              \
  do {                                                                                \
    const int covlm_rc_ = (expr);                                                     \
    if (covlm_rc_ != SQLITE_OK && covlm_rc_ != SQLITE_DONE && covlm_rc_ != SQLITE_ROW) \
      ::covlm::db::throw_sqlite((handle_), covlm_rc_, #expr, __FILE__, __LINE__);     \
  } while (0)

enum class Durability { Full, Normal };

class Connection {
 public:
  // Opens (creating if asked) with WAL, a busy timeout, foreign keys on.
  Connection(const std::filesystem::path& path, bool create, Durability durability);
  // Opens read-only (URI mode=ro): no journal-mode pragma and nothing written, so it works on a
  // read-only file in a read-only folder. A WAL database whose folder cannot hold the -shm file
  // is opened immutable when no -wal file is left (nobody can be writing it then).
  struct ReadOnly {};
  Connection(const std::filesystem::path& path, ReadOnly);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  sqlite3* handle() const { return db_; }
  const std::string& path() const { return path_; }
  bool read_only() const { return read_only_; }
  void exec(std::string_view sql);
  int user_version();
  void set_user_version(int v);
  int64_t last_insert_rowid() const { return sqlite3_last_insert_rowid(db_); }
  int64_t changes() const { return sqlite3_changes64(db_); }  // rows the last statement changed

 private:
  sqlite3* db_ = nullptr;
  std::string path_;
  bool read_only_ = false;
};

class Statement {
 public:
  Statement(Connection& c, std::string_view sql);
  ~Statement();
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  Statement& bind(int i, int64_t v);
  Statement& bind(int i, int v) { return bind(i, static_cast<int64_t>(v)); }
  Statement& bind(int i, double v);
  Statement& bind(int i, std::string_view v);
  Statement& bind(int i, const char* v) { return bind(i, std::string_view(v)); }
  Statement& bind(int i, const std::string& v) { return bind(i, std::string_view(v)); }
  Statement& bind_null(int i);
  template <typename T>
  Statement& bind(int i, const std::optional<T>& v) {
    return v ? bind(i, *v) : bind_null(i);
  }

  // True while a row is available.
  bool step();
  // Runs to completion (for statements without results).
  void run();
  void reset();

  int64_t int64(int col) const { return sqlite3_column_int64(stmt_, col); }
  int integer(int col) const { return sqlite3_column_int(stmt_, col); }
  double real(int col) const { return sqlite3_column_double(stmt_, col); }
  std::string text(int col) const;
  int column_count() const { return sqlite3_column_count(stmt_); }
  bool is_null(int col) const { return sqlite3_column_type(stmt_, col) == SQLITE_NULL; }

 private:
  Connection& conn_;
  sqlite3_stmt* stmt_ = nullptr;
};

// Resets a statement and clears its bindings when it goes out of scope.
class ResetGuard {
 public:
  explicit ResetGuard(Statement& s) : s_(s) {}
  ~ResetGuard() { s_.reset(); }
  ResetGuard(const ResetGuard&) = delete;
  ResetGuard& operator=(const ResetGuard&) = delete;

 private:
  Statement& s_;
};

// SQLite's clock as ISO 8601 UTC with milliseconds ("2026-12-17T21:50:03.123Z"): the one format
// every stored time uses.
std::string now_utc(Connection& c);
// An RFC 3339 time in UTC ("2026-12-17T21:50:03Z", "2026-12-17T21:50:03.1234+00:00") in now_utc's
// form, or nullopt with `why` saying what is wrong: a calendar date (leap years included), hours
// 00-23, minutes and seconds 00-59, and Z or +00:00 (a local offset is refused, not converted).
std::optional<std::string> canonical_utc(std::string_view text, std::string* why = nullptr);

// BEGIN IMMEDIATE ... COMMIT; rolls back unless commit() was called.
class Transaction {
 public:
  explicit Transaction(Connection& c);
  ~Transaction();
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;
  void commit();

 private:
  Connection& conn_;
  bool done_ = false;
};

}  // namespace covlm::db
