#include "codetalker/serve/store.h"

#include <sqlite3.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <numeric>
#include <set>

#include "codetalker/io/error.h"

namespace codetalker::serve {

const char* side_name(Side s) { return s == Side::Left ? "left" : "right"; }

std::optional<Side> parse_side(const std::string& s) {
  if (s == "left") return Side::Left;
  if (s == "right") return Side::Right;
  return std::nullopt;
}

int video_on(Side side, bool swapped) { return (side == Side::Left) == swapped ? 1 : 0; }

std::string random_token() { return random_hex(16); }

bool valid_token(const std::string& s) {
  if (s.size() != 32) return false;
  for (char c : s)
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  return true;
}

namespace {

Result fail(Status status, std::string message) {
  Result r;
  r.status = status;
  r.message = std::move(message);
  return r;
}

// Uniform in [0, n) by rejection from 64 random bits.
uint64_t random_below(uint64_t n) {
  const uint64_t limit = UINT64_MAX - UINT64_MAX % n;
  for (;;) {
    uint64_t r;
    os_random(&r, sizeof r);
    if (r < limit) return r % n;
  }
}

std::string completion_code() {
  static const char* alphabet = "ABCDEFGHJKMNPQRSTVWXYZ0123456789";  // no I L O U
  std::string c;
  for (int i = 0; i < 12; ++i) {
    if (i == 4 || i == 8) c += '-';
    c += alphabet[random_below(32)];
  }
  return c;
}

class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql, const std::string& path) : db_(db), path_(path) {
    if (sqlite3_prepare_v2(db, sql, -1, &s_, nullptr) != SQLITE_OK)
      throw FormatError(path, std::string("sqlite: ") + sqlite3_errmsg(db));
  }
  ~Stmt() { sqlite3_finalize(s_); }
  Stmt& bind(int i, int64_t v) { return check(sqlite3_bind_int64(s_, i, v)); }
  Stmt& bind(int i, double v) { return check(sqlite3_bind_double(s_, i, v)); }
  Stmt& bind(int i, const std::string& v) {
    return check(sqlite3_bind_text(s_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
  }
  Stmt& bind_null(int i) { return check(sqlite3_bind_null(s_, i)); }
  bool step() {
    const int rc = sqlite3_step(s_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    throw FormatError(path_, std::string("sqlite: ") + sqlite3_errmsg(db_));
  }
  int64_t i64(int c) { return sqlite3_column_int64(s_, c); }
  double real(int c) { return sqlite3_column_double(s_, c); }
  bool null(int c) { return sqlite3_column_type(s_, c) == SQLITE_NULL; }
  std::string text(int c) {
    const auto* t = sqlite3_column_text(s_, c);
    return t ? std::string(reinterpret_cast<const char*>(t), static_cast<size_t>(sqlite3_column_bytes(s_, c))) : "";
  }

 private:
  Stmt& check(int rc) {
    if (rc != SQLITE_OK) throw FormatError(path_, std::string("sqlite: ") + sqlite3_errmsg(db_));
    return *this;
  }
  sqlite3* db_;
  sqlite3_stmt* s_ = nullptr;
  const std::string& path_;
};

// BEGIN IMMEDIATE ... COMMIT; rolled back when destroyed uncommitted.
class Transaction {
 public:
  Transaction(sqlite3* db, const std::string& path) : db_(db), path_(path) { run("BEGIN IMMEDIATE"); }
  ~Transaction() {
    if (!done_) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
  }
  void commit() {
    run("COMMIT");
    done_ = true;
  }

 private:
  void run(const char* sql) {
    char* err = nullptr;
    if (sqlite3_exec(db_, sql, nullptr, nullptr, &err) != SQLITE_OK) {
      std::string m = err ? err : "error";
      sqlite3_free(err);
      throw FormatError(path_, "sqlite: " + m);
    }
  }
  sqlite3* db_;
  const std::string& path_;
  bool done_ = false;
};

const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS participants(
  id INTEGER PRIMARY KEY, token TEXT NOT NULL UNIQUE, started_at REAL NOT NULL,
  finished_at REAL, code TEXT, user_agent TEXT NOT NULL DEFAULT '');
CREATE TABLE IF NOT EXISTS assignments(
  participant INTEGER NOT NULL REFERENCES participants(id), position INTEGER NOT NULL,
  pair TEXT NOT NULL, swapped INTEGER NOT NULL,
  PRIMARY KEY(participant, position), UNIQUE(participant, pair));
CREATE TABLE IF NOT EXISTS plays(
  id INTEGER PRIMARY KEY, participant INTEGER NOT NULL REFERENCES participants(id),
  pair TEXT NOT NULL, side TEXT NOT NULL CHECK(side IN ('left','right')),
  video TEXT NOT NULL CHECK(video IN ('a','b')), at REAL NOT NULL);
CREATE INDEX IF NOT EXISTS plays_by_participant ON plays(participant, pair, side);
CREATE TABLE IF NOT EXISTS answers(
  participant INTEGER NOT NULL REFERENCES participants(id), pair TEXT NOT NULL,
  question INTEGER NOT NULL, side TEXT NOT NULL CHECK(side IN ('left','right')), at REAL NOT NULL,
  PRIMARY KEY(participant, pair, question));
)sql";

}  // namespace

StudyStore::StudyStore(const Study& study, const std::string& db_path) : StudyStore(study, db_path, Options{}) {}

StudyStore::StudyStore(const Study& study, const std::string& db_path, Options options)
    : study_(study), path_(db_path), options_(std::move(options)) {
  if (options_.read_only) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(db_path, ec)) throw FormatError(db_path, "no such study database");
  }
  // Read-only use still opens read-write (never writing): a WAL reader needs the -shm file.
  const int flags = options_.read_only ? SQLITE_OPEN_READWRITE : (SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE);
  if (sqlite3_open_v2(db_path.c_str(), &db_, flags | SQLITE_OPEN_FULLMUTEX, nullptr) != SQLITE_OK) {
    std::string m = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw FormatError(db_path, "cannot open the study database: " + m);
  }
  try {
    sqlite3_busy_timeout(db_, 5000);
    exec("PRAGMA foreign_keys=ON");
    if (!options_.read_only) {
      Stmt wal(db_, "PRAGMA journal_mode=WAL", path_);
      if (!wal.step() || wal.text(0) != "wal") throw FormatError(path_, "the database cannot use WAL journaling");
      exec("PRAGMA synchronous=FULL");
      exec(kSchema);
    }
    const std::string fp = study_.fingerprint();
    std::optional<std::string> stored;
    {
      Stmt q(db_, "SELECT value FROM meta WHERE key='study_fingerprint'", path_);
      if (q.step()) stored = q.text(0);
    }
    if (!stored) {
      if (options_.read_only) throw FormatError(db_path, "not a study database (no study fingerprint)");
      Transaction t(db_, path_);
      Stmt(db_, "INSERT INTO meta(key, value) VALUES('schema_version', '1')", path_).step();
      Stmt(db_, "INSERT INTO meta(key, value) VALUES('study_fingerprint', ?)", path_).bind(1, fp).step();
      t.commit();
    } else if (*stored != fp) {
      throw FormatError(db_path, "this database belongs to a different study (its pairs, methods, videos or "
                                 "questions differ from the study file): use a new --db");
    }
  } catch (...) {
    sqlite3_close(db_);
    db_ = nullptr;
    throw;
  }
}

StudyStore::~StudyStore() { sqlite3_close(db_); }

double StudyStore::now() const {
  if (options_.clock) return options_.clock();
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

void StudyStore::exec(const char* sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql, nullptr, nullptr, &err) != SQLITE_OK) {
    std::string m = err ? err : "error";
    sqlite3_free(err);
    throw FormatError(path_, "sqlite: " + m);
  }
}

std::optional<ParticipantState> StudyStore::load(const std::string& token) {
  if (!valid_token(token)) return std::nullopt;
  ParticipantState p;
  {
    Stmt q(db_, "SELECT id, started_at, finished_at, code FROM participants WHERE token=?", path_);
    q.bind(1, token);
    if (!q.step()) return std::nullopt;
    p.id = q.i64(0);
    p.token = token;
    p.started_at = q.real(1);
    if (!q.null(2)) p.finished_at = q.real(2);
    p.code = q.text(3);
  }
  {
    Stmt q(db_, "SELECT pair, swapped FROM assignments WHERE participant=? ORDER BY position", path_);
    q.bind(1, p.id);
    while (q.step()) p.order.push_back({q.text(0), q.i64(1) != 0});
  }
  for (const auto& a : p.order) {
    p.plays[a.pair] = {0, 0};
    p.answers[a.pair] = std::vector<int>(study_.questions.size(), -1);
  }
  {
    Stmt q(db_, "SELECT pair, side, COUNT(*) FROM plays WHERE participant=? GROUP BY pair, side", path_);
    q.bind(1, p.id);
    while (q.step()) {
      auto it = p.plays.find(q.text(0));
      if (it != p.plays.end()) it->second[q.text(1) == "left" ? 0 : 1] = static_cast<int>(q.i64(2));
    }
  }
  {
    Stmt q(db_, "SELECT pair, question, side FROM answers WHERE participant=?", path_);
    q.bind(1, p.id);
    while (q.step()) {
      auto it = p.answers.find(q.text(0));
      const int64_t qi = q.i64(1);
      if (it != p.answers.end() && qi >= 0 && qi < static_cast<int64_t>(it->second.size()))
        it->second[static_cast<size_t>(qi)] = q.text(2) == "left" ? 0 : 1;
    }
  }
  return p;
}

std::optional<ParticipantState> StudyStore::create_participant(const std::string& user_agent, Result* why) {
  if (options_.read_only) throw Error(path_ + ": opened read-only");
  std::lock_guard<std::mutex> lock(mutex_);
  Transaction t(db_, path_);
  {
    Stmt q(db_, "SELECT COUNT(*) FROM participants", path_);
    q.step();
    if (q.i64(0) >= options_.max_participants) {
      if (why) *why = fail(Status::Full, "the study has reached its participant limit");
      return std::nullopt;
    }
  }
  std::vector<size_t> order(study_.pairs.size());
  std::iota(order.begin(), order.end(), size_t(0));
  for (size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[random_below(i)]);
  const std::string token = random_token();
  Stmt ins(db_, "INSERT INTO participants(token, started_at, user_agent) VALUES(?, ?, ?)", path_);
  ins.bind(1, token).bind(2, now()).bind(3, user_agent.substr(0, 256)).step();
  const int64_t id = sqlite3_last_insert_rowid(db_);
  for (size_t pos = 0; pos < order.size(); ++pos) {
    Stmt a(db_, "INSERT INTO assignments(participant, position, pair, swapped) VALUES(?, ?, ?, ?)", path_);
    a.bind(1, id).bind(2, static_cast<int64_t>(pos)).bind(3, study_.pairs[order[pos]].id)
        .bind(4, static_cast<int64_t>(random_below(2)))
        .step();
  }
  t.commit();
  return load(token);
}

std::optional<ParticipantState> StudyStore::participant(const std::string& token) {
  std::lock_guard<std::mutex> lock(mutex_);
  return load(token);
}

namespace {
const Assignment* find_pair(const ParticipantState& p, const std::string& pair) {
  for (const auto& a : p.order)
    if (a.pair == pair) return &a;
  return nullptr;
}
}  // namespace

Result StudyStore::record_play(const std::string& token, const std::string& pair, Side side) {
  if (options_.read_only) throw Error(path_ + ": opened read-only");
  std::lock_guard<std::mutex> lock(mutex_);
  Transaction t(db_, path_);
  auto p = load(token);
  if (!p) return fail(Status::UnknownParticipant, "unknown participant token");
  const Assignment* a = find_pair(*p, pair);
  if (!a) return fail(Status::UnknownPair, "no pair '" + pair + "' in this study");
  if (p->finished_at) return fail(Status::AlreadyFinished, "this participant has already finished");
  const int used = p->plays[pair][side == Side::Left ? 0 : 1];
  if (used >= study_.max_plays) {
    return fail(Status::PlayLimit, "this video was already played " + std::to_string(used) + " times (the limit)");
  }
  Stmt ins(db_, "INSERT INTO plays(participant, pair, side, video, at) VALUES(?, ?, ?, ?, ?)", path_);
  ins.bind(1, p->id).bind(2, pair).bind(3, std::string(side_name(side)))
      .bind(4, std::string(video_on(side, a->swapped) == 0 ? "a" : "b")).bind(5, now()).step();
  t.commit();
  Result r;
  r.plays_left = study_.max_plays - used - 1;
  return r;
}

Result StudyStore::record_answer(const std::string& token, const std::string& pair, int question, Side choice) {
  if (options_.read_only) throw Error(path_ + ": opened read-only");
  std::lock_guard<std::mutex> lock(mutex_);
  Transaction t(db_, path_);
  auto p = load(token);
  if (!p) return fail(Status::UnknownParticipant, "unknown participant token");
  if (!find_pair(*p, pair)) return fail(Status::UnknownPair, "no pair '" + pair + "' in this study");
  if (question < 0 || question >= static_cast<int>(study_.questions.size()))
    return fail(Status::BadQuestion, "question must be 0.." + std::to_string(study_.questions.size() - 1));
  if (p->finished_at) return fail(Status::AlreadyFinished, "this participant has already finished");
  if (p->answers[pair][static_cast<size_t>(question)] >= 0)
    return fail(Status::AlreadyAnswered, "this question of this pair was already answered");
  const auto& plays = p->plays[pair];
  if (plays[0] < 1 || plays[1] < 1) return fail(Status::NotPlayed, "play both videos of the pair before answering");
  Stmt ins(db_, "INSERT INTO answers(participant, pair, question, side, at) VALUES(?, ?, ?, ?, ?)", path_);
  ins.bind(1, p->id).bind(2, pair).bind(3, static_cast<int64_t>(question)).bind(4, std::string(side_name(choice)))
      .bind(5, now()).step();
  t.commit();
  return {};
}

Result StudyStore::finish(const std::string& token) {
  if (options_.read_only) throw Error(path_ + ": opened read-only");
  std::lock_guard<std::mutex> lock(mutex_);
  Transaction t(db_, path_);
  auto p = load(token);
  if (!p) return fail(Status::UnknownParticipant, "unknown participant token");
  Result r;
  if (p->finished_at) {  // idempotent: a reload after finishing shows the same code
    r.code = p->code;
    return r;
  }
  int missing = 0;
  for (const auto& [pair, answers] : p->answers)
    for (int a : answers) missing += a < 0;
  if (missing > 0) return fail(Status::Incomplete, std::to_string(missing) + " questions are still unanswered");
  r.code = completion_code();
  Stmt up(db_, "UPDATE participants SET finished_at=?, code=? WHERE id=?", path_);
  up.bind(1, now()).bind(2, r.code).bind(3, p->id).step();
  t.commit();
  return r;
}

StudyData StudyStore::data() {
  std::lock_guard<std::mutex> lock(mutex_);
  StudyData d;
  {
    Stmt q(db_, "SELECT id, started_at, finished_at FROM participants ORDER BY id", path_);
    while (q.step()) {
      ParticipantRecord r{q.i64(0), q.real(1), std::nullopt};
      if (!q.null(2)) r.finished_at = q.real(2);
      d.participants.push_back(r);
    }
  }
  Stmt q(db_,
         "SELECT a.participant, a.pair, a.question, a.side, s.swapped, a.at FROM answers a "
         "JOIN assignments s ON s.participant = a.participant AND s.pair = a.pair "
         "ORDER BY a.participant, a.at, a.pair, a.question",
         path_);
  while (q.step()) {
    AnswerRecord r;
    r.participant = q.i64(0);
    r.pair = q.text(1);
    r.question = static_cast<int>(q.i64(2));
    r.side = q.text(3) == "left" ? Side::Left : Side::Right;
    r.swapped = q.i64(4) != 0;
    r.at = q.real(5);
    d.answers.push_back(r);
  }
  return d;
}

}  // namespace codetalker::serve
