#include "db/sqlite.h"

#include <unistd.h>

#include <cctype>
#include <cstdio>

#include <chrono>
#include <thread>

namespace covlm::db {

void throw_sqlite(sqlite3* db, int rc, const char* what, const char* file, int line) {
  // The database file first: with several databases open, the error must say which one; a
  // damaged file is the user's to fix, so that is said too.
  const char* file_name = db ? sqlite3_db_filename(db, "main") : nullptr;
  std::string msg = file_name && *file_name ? std::string(file_name) + ": " : std::string("the database: ");
  if ((rc & 0xff) == SQLITE_CORRUPT || (rc & 0xff) == SQLITE_NOTADB) msg += "the database file is corrupt; ";
  msg += std::string("SQLite error ") + std::to_string(rc) + " (" + sqlite3_errstr(rc) + ")";
  if (db) msg += std::string(": ") + sqlite3_errmsg(db);
  msg += std::string(" in ") + what + " at " + file + ":" + std::to_string(line);
  throw SqliteError(msg);
}

Connection::Connection(const std::filesystem::path& path, bool create, Durability durability)
    : path_(path.string()) {
  const int flags = SQLITE_OPEN_READWRITE | (create ? SQLITE_OPEN_CREATE : 0) | SQLITE_OPEN_NOMUTEX;
  const int rc = sqlite3_open_v2(path_.c_str(), &db_, flags, nullptr);
  if (rc != SQLITE_OK) {
    std::string msg = path_ + ": cannot open the work database: " + sqlite3_errstr(rc);
    sqlite3_close(db_);
    db_ = nullptr;
    throw SqliteError(msg);
  }
  sqlite3_busy_timeout(db_, 30000);
  exec("PRAGMA journal_mode=WAL");
  exec(durability == Durability::Full ? "PRAGMA synchronous=FULL" : "PRAGMA synchronous=NORMAL");
  exec("PRAGMA foreign_keys=ON");
}

namespace {

// RFC 3986 percent-encoding of what a file: URI path may not carry as is.
std::string uri_path(const std::string& p) {
  static const char* hex = "0123456789ABCDEF";
  std::string out;
  for (const unsigned char ch : p) {
    if (std::isalnum(ch) || ch == '/' || ch == '.' || ch == '_' || ch == '-' || ch == '~') {
      out += static_cast<char>(ch);
    } else {
      out += '%';
      out += hex[ch >> 4];
      out += hex[ch & 15];
    }
  }
  return out;
}

// Opens and reads the schema once, so a file SQLite cannot read fails here, naming the file.
int open_and_probe(const std::string& uri, sqlite3** db) {
  int rc = sqlite3_open_v2(uri.c_str(), db, SQLITE_OPEN_READONLY | SQLITE_OPEN_URI | SQLITE_OPEN_NOMUTEX, nullptr);
  if (rc == SQLITE_OK) rc = sqlite3_exec(*db, "SELECT count(*) FROM sqlite_master", nullptr, nullptr, nullptr);
  if (rc != SQLITE_OK) {
    sqlite3_close(*db);
    *db = nullptr;
  }
  return rc;
}

}  // namespace

Connection::Connection(const std::filesystem::path& path, ReadOnly) : path_(path.string()), read_only_(true) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw SqliteError(path_ + ": no such work database");
  std::string abs = std::filesystem::absolute(path, ec).string();
  if (ec) abs = path_;
  const std::string uri = "file:" + uri_path(abs) + "?mode=ro";
  int rc = open_and_probe(uri, &db_);
  // WAL needs a -shm file beside the database; in a folder nobody may write, with no -wal left
  // over (so no writer is active and nothing is uncheckpointed), the file can only be read as is.
  const bool folder_read_only = ::access(std::filesystem::path(abs).parent_path().c_str(), W_OK) != 0;
  if (rc != SQLITE_OK && folder_read_only && !std::filesystem::exists(abs + "-wal", ec))
    rc = open_and_probe(uri + "&immutable=1", &db_);
  if (rc != SQLITE_OK)
    throw SqliteError(path_ + ": cannot open the work database read-only: " + sqlite3_errstr(rc));
  sqlite3_busy_timeout(db_, 30000);
  exec("PRAGMA foreign_keys=ON");
}

Connection::~Connection() {
  if (db_) sqlite3_close_v2(db_);
}

void Connection::exec(std::string_view sql) {
  char* err = nullptr;
  const std::string s(sql);
  const int rc = sqlite3_exec(db_, s.c_str(), nullptr, nullptr, &err);
  if (rc != SQLITE_OK) {
    std::string msg = path_ + ": " + (err ? err : sqlite3_errstr(rc)) + " in: " + s.substr(0, 120);
    sqlite3_free(err);
    throw SqliteError(msg);
  }
}

int Connection::user_version() {
  Statement s(*this, "PRAGMA user_version");
  s.step();
  return s.integer(0);
}

void Connection::set_user_version(int v) { exec("PRAGMA user_version=" + std::to_string(v)); }

Statement::Statement(Connection& c, std::string_view sql) : conn_(c) {
  COVLM_SQLITE_CALL(c.handle(), sqlite3_prepare_v3(c.handle(), sql.data(), static_cast<int>(sql.size()),
                                                   SQLITE_PREPARE_PERSISTENT, &stmt_, nullptr));
}

Statement::~Statement() { sqlite3_finalize(stmt_); }

Statement& Statement::bind(int i, int64_t v) {
  COVLM_SQLITE_CALL(conn_.handle(), sqlite3_bind_int64(stmt_, i, v));
  return *this;
}
Statement& Statement::bind(int i, double v) {
  COVLM_SQLITE_CALL(conn_.handle(), sqlite3_bind_double(stmt_, i, v));
  return *this;
}
Statement& Statement::bind(int i, std::string_view v) {
  COVLM_SQLITE_CALL(conn_.handle(), sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()),
                                                      SQLITE_TRANSIENT));
  return *this;
}
Statement& Statement::bind_null(int i) {
  COVLM_SQLITE_CALL(conn_.handle(), sqlite3_bind_null(stmt_, i));
  return *this;
}

bool Statement::step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  throw_sqlite(conn_.handle(), rc, sqlite3_sql(stmt_), __FILE__, __LINE__);
}

void Statement::run() {
  while (step()) {
  }
}

void Statement::reset() {
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

std::string Statement::text(int col) const {
  const unsigned char* p = sqlite3_column_text(stmt_, col);
  if (!p) return {};
  return std::string(reinterpret_cast<const char*>(p), static_cast<size_t>(sqlite3_column_bytes(stmt_, col)));
}

Transaction::Transaction(Connection& c) : conn_(c) { conn_.exec("BEGIN IMMEDIATE"); }

Transaction::~Transaction() {
  if (!done_) {
    try {
      conn_.exec("ROLLBACK");
    } catch (...) {
      // A failed rollback leaves SQLite to roll back on close; nothing more we can do here.
    }
  }
}

void Transaction::commit() {
  conn_.exec("COMMIT");
  done_ = true;
}

std::string now_utc(Connection& c) {
  Statement s(c, "SELECT strftime('%Y-%m-%dT%H:%M:%fZ', 'now')");
  s.step();
  return s.text(0);
}

std::optional<std::string> canonical_utc(std::string_view t, std::string* why) {
  auto fail = [&](const std::string& m) -> std::optional<std::string> {
    if (why) *why = m;
    return std::nullopt;
  };
  auto digits = [&](size_t at, size_t n, int& out) {
    if (at + n > t.size()) return false;
    out = 0;
    for (size_t i = at; i < at + n; ++i) {
      if (t[i] < '0' || t[i] > '9') return false;
      out = out * 10 + (t[i] - '0');
    }
    return true;
  };
  const std::string expected = "expected an RFC 3339 UTC time such as 2026-12-17T21:50:03Z";
  int y = 0, mo = 0, d = 0, h = 0, mi = 0, sec = 0;
  if (!digits(0, 4, y) || t.size() < 20 || t[4] != '-' || !digits(5, 2, mo) || t[7] != '-' || !digits(8, 2, d) ||
      t[10] != 'T' || !digits(11, 2, h) || t[13] != ':' || !digits(14, 2, mi) || t[16] != ':' || !digits(17, 2, sec))
    return fail(expected);
  const bool leap = (y % 4 == 0 && y % 100 != 0) || y % 400 == 0;
  const int month_days[] = {31, leap ? 29 : 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
  if (y < 1 || mo < 1 || mo > 12 || d < 1 || d > month_days[mo - 1]) return fail("no such date; " + expected);
  if (h > 23 || mi > 59 || sec > 59) return fail("no such time of day; " + expected);
  size_t i = 19;
  std::string millis = "000";
  if (i < t.size() && t[i] == '.') {
    size_t j = ++i;
    while (j < t.size() && t[j] >= '0' && t[j] <= '9') ++j;
    if (j == i) return fail(expected);
    for (size_t k = 0; k < 3 && i + k < j; ++k) millis[k] = t[i + k];
    i = j;
  }
  const std::string_view zone = t.substr(i);
  if (zone != "Z" && zone != "+00:00" && zone != "-00:00")
    return fail("not UTC (ends in '" + std::string(zone) + "', expected Z or +00:00); " + expected);
  char out[64];
  std::snprintf(out, sizeof out, "%04d-%02d-%02dT%02d:%02d:%02d.%sZ", y, mo, d, h, mi, sec, millis.c_str());
  return std::string(out);
}

}  // namespace covlm::db
