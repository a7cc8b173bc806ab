// One contract, two job stores: every test below runs against the embedded SQLite store and
// against the PostgreSQL store on a real server (a throw-away cluster, see pg_cluster.h).
// Then the PostgreSQL store's own duties: its schema under replicas that start together, bad
// connection settings at start-up, and a database that goes away and comes back.
#include <atomic>
#include <fstream>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <thread>

#include <gtest/gtest.h>

#include "core/error.h"
#include "pg_cluster.h"
#include "server/asset_store.h"
#include "server/config.h"
#include "server/job_store_postgres.h"
#include "server/job_store_sqlite.h"
#include "server/shared_queue.h"
#include "support/test_support.h"

namespace a3d::server {
namespace {

// Process-wide: gtest_discover_tests runs each test in its own process, so each gets one cluster.
test::PgCluster& cluster() {
  static test::PgCluster c;
  return c;
}

// Opens stores of one backend over one location: open() again is a restart, or another replica.
class Backend {
 public:
  explicit Backend(const std::string& kind) : kind_(kind) {
    if (kind_ == "sqlite") location_ = test::temp_dir("a3d-contract");
    else location_ = cluster().create_database();
  }
  std::unique_ptr<JobStore> open() const {
    if (kind_ == "sqlite") return std::make_unique<SqliteJobStore>(location_);
    return std::make_unique<PostgresJobStore>(PostgresOptions{location_, cluster().password_file(), 4});
  }

 private:
  std::string kind_;
  std::string location_;
};

StoredJob make_job(const std::string& id, int64_t created_ms, pb::JobState state = pb::JOB_STATE_QUEUED,
                   const std::string& owner = "") {
  StoredJob job;
  job.info.set_id(id);
  job.info.set_kind(pb::JOB_KIND_DIAGNOSTIC);
  job.info.set_state(state);
  job.info.set_created_unix_ms(created_ms);
  job.request.mutable_diagnostic()->set_steps(3);
  job.request_digest = "digest-" + id;
  job.owner = owner;
  return job;
}

pb::JobEvent make_event(const std::string& id, int64_t sequence) {
  pb::JobEvent e;
  e.set_job_id(id);
  e.set_sequence(sequence);
  e.set_unix_ms(1000 + sequence);
  e.mutable_progress()->set_step(static_cast<int>(sequence));
  return e;
}

void finish(JobStore& store, const std::string& id, pb::JobState state, int64_t finished_ms) {
  pb::Job info = store.load(id)->info;
  info.set_state(state);
  info.set_finished_unix_ms(finished_ms);
  store.update(info);
}

// The code of the a3d::Error that `f` throws; nullopt when it throws none.
std::optional<ErrorCode> code_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.code();
  }
  return std::nullopt;
}

class JobStoreContract : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    ASSERT_NO_THROW(backend_ = std::make_unique<Backend>(GetParam()));
    store_ = backend_->open();
  }
  std::unique_ptr<Backend> backend_;
  std::unique_ptr<JobStore> store_;
};

TEST_P(JobStoreContract, RecordsRoundTripAndATakenIdIsRefused) {
  JobStore& s = *store_;
  EXPECT_FALSE(s.load("missing"));
  StoredJob job = make_job("j1", 100, pb::JOB_STATE_QUEUED, "alice");
  job.request.mutable_diagnostic()->set_steps(7);
  s.insert(job);
  auto loaded = s.load("j1");
  ASSERT_TRUE(loaded);
  EXPECT_EQ(loaded->info.state(), pb::JOB_STATE_QUEUED);
  EXPECT_EQ(loaded->info.created_unix_ms(), 100);
  EXPECT_EQ(loaded->request.diagnostic().steps(), 7);
  EXPECT_EQ(loaded->request_digest, "digest-j1");
  EXPECT_EQ(loaded->owner, "alice");

  pb::Job info = loaded->info;
  info.set_state(pb::JOB_STATE_RUNNING);
  info.set_started_unix_ms(150);
  s.update(info);
  EXPECT_EQ(s.load("j1")->info.state(), pb::JOB_STATE_RUNNING);
  EXPECT_EQ(s.load("j1")->info.started_unix_ms(), 150);

  EXPECT_EQ(code_of([&] { s.insert(make_job("j1", 200)); }), ErrorCode::kFailedPrecondition);
  EXPECT_TRUE(s.writable()) << "a refused duplicate is not a fault of the store: " << s.fault();
  EXPECT_EQ(s.load("j1")->info.created_unix_ms(), 100);  // the first record stands
}

TEST_P(JobStoreContract, EventsAreNumberedOrderedAndNeverDuplicated) {
  JobStore& s = *store_;
  s.insert_with_event(make_job("j1", 100), make_event("j1", 1));
  for (int seq = 2; seq <= 5; ++seq) s.append_event(make_event("j1", seq));
  const auto all = s.events("j1", 0);
  ASSERT_EQ(all.size(), 5u);
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ(all[i].sequence(), i + 1);
    EXPECT_EQ(all[i].progress().step(), i + 1);
  }
  const auto tail = s.events("j1", 3);
  ASSERT_EQ(tail.size(), 2u);
  EXPECT_EQ(tail[0].sequence(), 4);
  EXPECT_TRUE(s.events("j1", 5).empty());
  EXPECT_TRUE(s.events("other", 0).empty());

  EXPECT_EQ(code_of([&] { s.append_event(make_event("j1", 3)); }), ErrorCode::kFailedPrecondition);
  EXPECT_EQ(s.events("j1", 2).front().progress().step(), 3);  // the first event 3 stands

  // A state change and its event go together; a taken sequence number refuses both.
  pb::Job info = s.load("j1")->info;
  info.set_state(pb::JOB_STATE_SUCCEEDED);
  info.set_last_sequence(6);
  pb::JobEvent ending = make_event("j1", 6);
  ending.mutable_state()->set_state(pb::JOB_STATE_SUCCEEDED);
  pb::Job wrong = info;
  wrong.set_state(pb::JOB_STATE_FAILED);
  EXPECT_EQ(code_of([&] { s.update_with_event(wrong, make_event("j1", 5)); }), ErrorCode::kFailedPrecondition);
  EXPECT_EQ(s.load("j1")->info.state(), pb::JOB_STATE_QUEUED);
  s.update_with_event(info, ending);
  EXPECT_EQ(s.load("j1")->info.state(), pb::JOB_STATE_SUCCEEDED);
  ASSERT_EQ(s.events("j1", 5).size(), 1u);
  EXPECT_EQ(s.events("j1", 5)[0].state().state(), pb::JOB_STATE_SUCCEEDED);

  // replace_ending rewrites the final event in place: no event 7.
  info.set_state(pb::JOB_STATE_FAILED);
  ending.mutable_state()->set_state(pb::JOB_STATE_FAILED);
  s.replace_ending(info, ending);
  EXPECT_EQ(s.load("j1")->info.state(), pb::JOB_STATE_FAILED);
  const auto last = s.events("j1", 5);
  ASSERT_EQ(last.size(), 1u);
  EXPECT_EQ(last[0].sequence(), 6);
  EXPECT_EQ(last[0].state().state(), pb::JOB_STATE_FAILED);
}

TEST_P(JobStoreContract, ResultsAreStoredWithTheirDigestAndReadBack) {
  JobStore& s = *store_;
  s.insert(make_job("j1", 100, pb::JOB_STATE_RUNNING));
  EXPECT_EQ(s.result_size("j1"), -1);
  EXPECT_FALSE(s.read_result("j1"));
  std::string bytes(300000, '\0');
  for (size_t i = 0; i < bytes.size(); ++i) bytes[i] = static_cast<char>((i * 7919) & 0xff);
  EXPECT_EQ(s.write_result("j1", bytes), sha256_hex(bytes));
  EXPECT_EQ(s.result_size("j1"), 300000);
  EXPECT_EQ(*s.read_result("j1"), bytes);  // binary-safe: NULs and high bytes survive
  // A second write (a job run again under its id) replaces the first.
  EXPECT_EQ(s.write_result("j1", "short"), sha256_hex("short"));
  EXPECT_EQ(*s.read_result("j1"), "short");
  EXPECT_EQ(s.result_size("j1"), 5);
}

TEST_P(JobStoreContract, ListingIsNewestFirstFilteredByStateOwnerAndTime) {
  JobStore& s = *store_;
  s.insert(make_job("a", 100, pb::JOB_STATE_QUEUED, "alice"));
  s.insert(make_job("b", 200, pb::JOB_STATE_RUNNING, "bob"));
  s.insert(make_job("c", 300, pb::JOB_STATE_QUEUED, ""));
  s.insert(make_job("d", 400, pb::JOB_STATE_QUEUED, "alice"));
  finish(s, "b", pb::JOB_STATE_SUCCEEDED, 500);
  auto ids = [](const std::vector<pb::Job>& jobs) {
    std::string out;
    for (const auto& j : jobs) out += j.id();
    return out;
  };
  EXPECT_EQ(ids(s.list({}, 10, 0)), "dcba");
  EXPECT_EQ(ids(s.list({}, 2, 0)), "dc");
  EXPECT_EQ(ids(s.list({}, 10, 300)), "ba");  // created before 300
  EXPECT_EQ(ids(s.list({pb::JOB_STATE_QUEUED}, 10, 0)), "dca");
  EXPECT_EQ(ids(s.list({pb::JOB_STATE_SUCCEEDED, pb::JOB_STATE_FAILED}, 10, 0)), "b");
  EXPECT_EQ(ids(s.list({}, 10, 0, std::string("alice"))), "dca");  // hers and the unowned one
  EXPECT_EQ(ids(s.list({pb::JOB_STATE_QUEUED}, 1, 0, std::string("bob"))), "c");
  EXPECT_EQ(s.list({}, 10, 0).front().state(), pb::JOB_STATE_QUEUED);
}

TEST_P(JobStoreContract, UnfinishedJobsComeOldestFirst) {
  JobStore& s = *store_;
  s.insert(make_job("late", 300, pb::JOB_STATE_QUEUED));
  s.insert(make_job("early", 100, pb::JOB_STATE_RUNNING));
  s.insert(make_job("done", 200, pb::JOB_STATE_RUNNING));
  finish(s, "done", pb::JOB_STATE_CANCELLED, 250);
  const auto unfinished = s.unfinished();
  ASSERT_EQ(unfinished.size(), 2u);
  EXPECT_EQ(unfinished[0].info.id(), "early");
  EXPECT_EQ(unfinished[1].info.id(), "late");
  EXPECT_EQ(unfinished[1].request_digest, "digest-late");
}

TEST_P(JobStoreContract, ExpiryRemovesOldAndSurplusJobsWithTheirEventsAndResults) {
  JobStore& s = *store_;
  for (int i = 0; i < 5; ++i) {
    const std::string id = "f" + std::to_string(i);
    s.insert_with_event(make_job(id, 100 + i, pb::JOB_STATE_RUNNING), make_event(id, 1));
    s.write_result(id, "result " + id);
    finish(s, id, pb::JOB_STATE_SUCCEEDED, 1000 * (i + 1));  // f0 finished at 1000 … f4 at 5000
  }
  s.insert(make_job("running", 50, pb::JOB_STATE_RUNNING));
  EXPECT_EQ(s.expire(/*finished_before_ms=*/1000, 10), 0);
  EXPECT_EQ(s.expire(/*finished_before_ms=*/2500, 10), 2);  // f0, f1
  EXPECT_FALSE(s.load("f0"));
  EXPECT_FALSE(s.load("f1"));
  EXPECT_TRUE(s.events("f1", 0).empty());
  EXPECT_FALSE(s.read_result("f1"));
  EXPECT_EQ(s.result_size("f1"), -1);
  EXPECT_EQ(s.expire(0, /*max_kept=*/2), 1);  // f2: beyond the newest two finished
  EXPECT_FALSE(s.load("f2"));
  EXPECT_TRUE(s.load("f3"));
  EXPECT_EQ(*s.read_result("f4"), "result f4");
  EXPECT_TRUE(s.load("running"));  // unfinished jobs never expire

  EXPECT_FALSE(s.remove_if("f3", pb::JOB_STATE_INTERRUPTED));  // not in that state: kept
  EXPECT_TRUE(s.load("f3"));
  EXPECT_TRUE(s.remove_if("f3", pb::JOB_STATE_SUCCEEDED));
  EXPECT_FALSE(s.load("f3"));
  EXPECT_TRUE(s.events("f3", 0).empty());
  EXPECT_FALSE(s.remove_if("nope", pb::JOB_STATE_SUCCEEDED));
}

TEST_P(JobStoreContract, ReferencedAssetsAndDataBytes) {
  JobStore& s = *store_;
  const int64_t empty = s.data_bytes();
  EXPECT_GE(empty, 0);
  StoredJob render = make_job("r", 100);
  render.request.mutable_render()->mutable_asset()->set_sha256(std::string(64, 'a'));
  s.insert(render);
  s.insert(make_job("d", 200));  // a diagnostic names no asset
  EXPECT_EQ(s.referenced_assets(), std::vector<std::string>{std::string(64, 'a')});
  s.write_result("r", std::string(2 << 20, 'x'));
  EXPECT_GE(s.data_bytes(), empty + (2 << 20) - (64 << 10)) << "a 2 MiB result counts";
}

TEST_P(JobStoreContract, EverythingSurvivesAReopen) {
  store_->insert_with_event(make_job("j1", 100, pb::JOB_STATE_RUNNING), make_event("j1", 1));
  store_->append_event(make_event("j1", 2));
  store_->write_result("j1", "bytes");
  finish(*store_, "j1", pb::JOB_STATE_SUCCEEDED, 900);
  store_.reset();
  const auto reopened = backend_->open();
  EXPECT_EQ(reopened->load("j1")->info.state(), pb::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(reopened->events("j1", 0).size(), 2u);
  EXPECT_EQ(*reopened->read_result("j1"), "bytes");
}

// Two stores over one location (two replicas, or a restart overlapping the old process), eight
// writer threads: every job and every event lands once, and each job's log has no gaps.
TEST_P(JobStoreContract, ConcurrentWritersLoseNothing) {
  const auto other = backend_->open();
  constexpr int kThreads = 8, kJobs = 12, kEvents = 6;
  std::atomic<int> failures{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t)
    threads.emplace_back([&, t] {
      JobStore& s = t % 2 ? *other : *store_;
      try {
        for (int j = 0; j < kJobs; ++j) {
          const std::string id = "t" + std::to_string(t) + "-" + std::to_string(j);
          s.insert_with_event(make_job(id, t * 1000 + j), make_event(id, 1));
          for (int e = 2; e <= kEvents; ++e) s.append_event(make_event(id, e));
          s.write_result(id, id);
        }
      } catch (const std::exception& e) {
        ADD_FAILURE() << e.what();
        ++failures;
      }
    });
  // Readers beside the writers.
  std::atomic<bool> done{false};
  std::thread reader([&] {
    while (!done) {
      for (const auto& job : store_->list({}, 20, 0)) {
        const auto events = other->events(job.id(), 0);
        for (size_t i = 0; i < events.size(); ++i)
          if (events[i].sequence() != static_cast<int64_t>(i + 1)) ++failures;
      }
    }
  });
  for (auto& t : threads) t.join();
  done = true;
  reader.join();
  EXPECT_EQ(failures.load(), 0);
  EXPECT_EQ(store_->list({}, 1000, 0).size(), static_cast<size_t>(kThreads * kJobs));
  for (int t = 0; t < kThreads; ++t)
    for (int j = 0; j < kJobs; ++j) {
      const std::string id = "t" + std::to_string(t) + "-" + std::to_string(j);
      EXPECT_EQ(other->events(id, 0).size(), static_cast<size_t>(kEvents)) << id;
      EXPECT_EQ(store_->read_result(id).value_or(""), id);
    }
  EXPECT_TRUE(store_->writable());
  EXPECT_TRUE(other->writable());
}

INSTANTIATE_TEST_SUITE_P(Backends, JobStoreContract, ::testing::Values("sqlite", "postgresql"),
                         [](const auto& info) { return info.param; });

// ---------------------------------------------------------------------------------------------
// PostgreSQL only.

PostgresOptions options_for(const std::string& uri) { return {uri, cluster().password_file(), 2}; }

int64_t count(const std::string& uri, const std::string& sql) {
  pg::Connection c({uri, "a3d-test-password"});
  return c.exec(sql.c_str()).int8(0, 0);
}

// Replicas that start together on an empty database: each gets a working store, and each
// schema step is applied once.
TEST(PostgresJobStore, ReplicasStartingTogetherMigrateTheSchemaOnce) {
  const std::string uri = cluster().create_database();
  constexpr int kReplicas = 8;
  std::vector<std::unique_ptr<PostgresJobStore>> stores(kReplicas);
  std::vector<std::string> errors(kReplicas);
  std::vector<std::thread> threads;
  for (int i = 0; i < kReplicas; ++i)
    threads.emplace_back([&, i] {
      try {
        stores[i] = std::make_unique<PostgresJobStore>(options_for(uri));
        stores[i]->insert(make_job("from-" + std::to_string(i), i));
      } catch (const std::exception& e) {
        errors[i] = e.what();
      }
    });
  for (auto& t : threads) t.join();
  for (int i = 0; i < kReplicas; ++i) EXPECT_EQ(errors[i], "") << "replica " << i;
  EXPECT_EQ(count(uri, "SELECT count(*) FROM a3d_schema_migrations"), PostgresJobStore::kSchemaVersion);
  EXPECT_EQ(count(uri, "SELECT count(*) FROM a3d_jobs"), kReplicas);
  EXPECT_EQ(stores[0]->schema_version(), PostgresJobStore::kSchemaVersion);
}

TEST(PostgresJobStore, ADatabaseFromANewerServerIsRefused) {
  const std::string uri = cluster().create_database();
  PostgresJobStore{options_for(uri)};
  pg::Connection({uri, "a3d-test-password"})
      .exec("INSERT INTO a3d_schema_migrations VALUES (99, 0)");
  try {
    PostgresJobStore store(options_for(uri));
    FAIL() << "a schema at version 99 was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kFailedPrecondition);
    EXPECT_NE(std::string(e.what()).find("schema version 99, newer than this server's"), std::string::npos)
        << e.what();
  }
}

std::string start_error(const ServerConfig& config) {
  try {
    open_job_store(config);
  } catch (const Error& e) {
    return fmt::format("{}: {}", static_cast<int>(e.code()), e.what());
  }
  return "opened";
}

TEST(PostgresJobStore, BadConnectionSettingsAreClearErrorsNamingTheSetting) {
  const std::string dir = test::temp_dir("a3d-pgbad");
  ServerConfig config;
  config.data_dir = dir;
  config.job_store = cluster().uri();
  config.job_store_password_file = dir + "/wrong";
  std::ofstream(dir + "/wrong") << "not-the-password\n";
  std::string error = start_error(config);
  EXPECT_NE(error.find("job_store"), std::string::npos) << error;
  EXPECT_NE(error.find("password authentication failed"), std::string::npos) << error;

  config.job_store_password_file = cluster().password_file();
  config.job_store = "postgresql:///postgres?host=" + dir + "&port=5432&user=a3d";  // no server there
  error = start_error(config);
  EXPECT_NE(error.find("job_store: cannot connect to PostgreSQL"), std::string::npos) << error;

  config.job_store = "postgresql://a3d:secret@localhost/postgres";
  error = start_error(config);
  EXPECT_NE(error.find("job_store: the connection string carries a password"), std::string::npos) << error;

  config.job_store = "postgresql://[broken";
  error = start_error(config);
  EXPECT_NE(error.find("job_store: not a valid PostgreSQL connection string"), std::string::npos) << error;

  config.job_store = "mysql://somewhere";
  error = start_error(config);
  EXPECT_NE(error.find("job_store: 'mysql://somewhere' is neither"), std::string::npos) << error;

  config.job_store = cluster().uri();
  config.job_store_password_file = dir + "/absent";
  error = start_error(config);
  EXPECT_NE(error.find("job_store_password_file: '" + dir + "/absent' cannot be read"), std::string::npos)
      << error;

  config.job_store_password_file = cluster().password_file();
  EXPECT_EQ(start_error(config), "opened");
}

// The database goes away under a running store (a crash, a fail-over): writes fail UNAVAILABLE
// and the store says it is not writable (health NOT_SERVING); when the database is back, the
// next write reconnects and the store is writable again. Nothing written before is lost.
TEST(PostgresJobStore, ALostDatabaseIsUnavailableUntilItComesBack) {
  const std::string uri = cluster().create_database();
  PostgresJobStore store(options_for(uri));
  std::vector<bool> changes;
  store.set_listener([&](bool writable, const std::string&) { changes.push_back(writable); });
  store.insert(make_job("before", 1));
  cluster().stop();
  EXPECT_EQ(code_of([&] { store.insert(make_job("during", 2)); }), ErrorCode::kUnavailable);
  EXPECT_FALSE(store.writable());
  EXPECT_NE(store.fault().find("PostgreSQL"), std::string::npos) << store.fault();
  EXPECT_EQ(code_of([&] { store.load("before"); }), ErrorCode::kUnavailable);
  cluster().start();
  // Every pooled connection broke; each reconnects on its next use.
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(store.load("before")) << i;
  store.insert(make_job("after", 3));
  EXPECT_TRUE(store.writable());
  EXPECT_FALSE(store.load("during"));
  EXPECT_EQ(changes, (std::vector<bool>{false, true}));
}

// ---------------------------------------------------------------------------------------------
// The PostgreSQL store's shared queue (shared_queue.h): two stores over one database are two
// replicas.

using std::chrono::milliseconds;

StoredJob queued_job(const std::string& id, int priority) {
  StoredJob job = make_job(id, 100, pb::JOB_STATE_QUEUED);
  job.info.set_priority(priority);
  job.info.set_last_sequence(1);
  return job;
}

pb::JobEvent queued_event(const std::string& id) {
  pb::JobEvent e = make_event(id, 1);
  e.clear_progress();
  e.mutable_state()->set_state(pb::JOB_STATE_QUEUED);
  return e;
}

void enqueue(SharedQueue& q, const std::string& id, int priority = 0, bool heavy = false) {
  bool accepted = false;
  q.enqueue(queued_job(id, priority), queued_event(id), heavy, 1000, &accepted);
  ASSERT_TRUE(accepted) << id;
}

struct TwoReplicas {
  std::string uri = cluster().create_database();
  PostgresJobStore a{options_for(uri)};
  PostgresJobStore b{options_for(uri)};
};

TEST(PostgresSharedQueue, ClaimsGoByPriorityThenFirstComeAndPoolsAreSeparate) {
  TwoReplicas r;
  for (const auto& [id, priority] : std::vector<std::pair<std::string, int>>{
           {"low-1", 0}, {"high-1", 5}, {"low-2", 0}, {"high-2", 5}, {"urgent", 10}})
    enqueue(r.a, id, priority);
  enqueue(r.b, "heavy-1", 10, /*heavy=*/true);
  EXPECT_EQ(r.b.queue_depth(false), 5);
  EXPECT_EQ(r.b.queue_depth(true), 1);
  std::string order;
  for (int i = 0; i < 5; ++i) {
    auto claimed = (i % 2 ? r.a : r.b).claim(false, milliseconds(10000));
    ASSERT_TRUE(claimed);
    order += claimed->job.info.id() + " ";
    ASSERT_EQ(claimed->events.size(), 1u);
    EXPECT_EQ(claimed->events[0].state().state(), pb::JOB_STATE_QUEUED);
  }
  EXPECT_EQ(order, "urgent high-1 high-2 low-1 low-2 ");
  EXPECT_FALSE(r.a.claim(false, milliseconds(10000)));
  auto heavy = r.a.claim(true, milliseconds(10000));
  ASSERT_TRUE(heavy);
  EXPECT_EQ(heavy->job.info.id(), "heavy-1");
  EXPECT_EQ(r.a.queue_depth(false) + r.a.queue_depth(true), 0);
}

// Eight claimers over two replicas race for 64 jobs: each job is claimed exactly once.
TEST(PostgresSharedQueue, ConcurrentClaimersNeverGetTheSameJob) {
  TwoReplicas r;
  constexpr int kJobs = 64;
  for (int i = 0; i < kJobs; ++i) enqueue(i % 2 ? r.a : r.b, "j" + std::to_string(i));
  std::mutex mu;
  std::multiset<std::string> claimed;
  std::vector<std::thread> threads;
  std::atomic<int> errors{0};
  for (int t = 0; t < 8; ++t)
    threads.emplace_back([&, t] {
      try {
        while (auto c = (t % 2 ? r.a : r.b).claim(false, milliseconds(10000))) {
          std::lock_guard lock(mu);
          claimed.insert(c->job.info.id());
        }
      } catch (const std::exception& e) {
        ADD_FAILURE() << e.what();
        ++errors;
      }
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(errors.load(), 0);
  EXPECT_EQ(claimed.size(), static_cast<size_t>(kJobs));
  for (const std::string& id : claimed) EXPECT_EQ(claimed.count(id), 1u) << id;
}

TEST(PostgresSharedQueue, TheQueueLimitCountsEveryReplicasJobs) {
  TwoReplicas r;
  bool accepted = false;
  EXPECT_EQ(r.a.enqueue(queued_job("1", 0), queued_event("1"), false, 3, &accepted), 0);
  EXPECT_TRUE(accepted);
  r.b.enqueue(queued_job("2", 0), queued_event("2"), true, 3, &accepted);  // the heavy pool counts too
  EXPECT_TRUE(accepted);
  r.a.enqueue(queued_job("3", 0), queued_event("3"), false, 3, &accepted);
  EXPECT_TRUE(accepted);
  EXPECT_EQ(r.b.enqueue(queued_job("4", 0), queued_event("4"), false, 3, &accepted), 3);
  EXPECT_FALSE(accepted);
  EXPECT_FALSE(r.b.load("4"));
  ASSERT_TRUE(r.a.claim(false, milliseconds(10000)));  // a claimed job leaves the queue
  r.b.enqueue(queued_job("4", 0), queued_event("4"), false, 3, &accepted);
  EXPECT_TRUE(accepted);
}

pb::Job running_info(const ClaimedJob& claimed) {
  pb::Job info = claimed.job.info;
  info.set_state(pb::JOB_STATE_RUNNING);
  info.set_last_sequence(2);
  return info;
}

pb::JobEvent state_event(const std::string& id, int64_t seq, pb::JobState state) {
  pb::JobEvent e;
  e.set_job_id(id);
  e.set_sequence(seq);
  e.mutable_state()->set_state(state);
  return e;
}

// A replica that stalls past its lease loses the job to another, and from then on every write
// it tries for that job is refused: its events, its ending, its result. The job's log stays
// gap-free and its result is written once, by the replica that holds the lease.
TEST(PostgresSharedQueue, AnExpiredLeaseMovesTheJobAndFencesTheOldOwner) {
  TwoReplicas r;
  enqueue(r.a, "job");
  auto first = r.a.claim(false, milliseconds(800));
  ASSERT_TRUE(first);
  r.a.update_with_event(running_info(*first), state_event("job", 2, pb::JOB_STATE_RUNNING));
  r.a.append_event(make_event("job", 3));
  pb::JobError error;
  error.set_message("lease expired");
  EXPECT_TRUE(r.b.recover_expired(true, error).empty()) << "the lease has not expired yet";
  std::this_thread::sleep_for(milliseconds(1000));  // A stalls: no renewal
  const auto recovered = r.b.recover_expired(/*requeue=*/true, error);
  ASSERT_EQ(recovered.size(), 1u);
  EXPECT_EQ(recovered[0].job_id, "job");
  EXPECT_EQ(recovered[0].state, pb::JOB_STATE_QUEUED);
  EXPECT_EQ(r.b.load("job")->info.state(), pb::JOB_STATE_QUEUED);

  EXPECT_THROW(r.a.append_event(make_event("job", 5)), LeaseLost);
  pb::Job done = running_info(*first);
  done.set_state(pb::JOB_STATE_SUCCEEDED);
  EXPECT_THROW(r.a.finish_with_result(done, state_event("job", 5, pb::JOB_STATE_SUCCEEDED), "A's result"),
               LeaseLost);
  EXPECT_FALSE(r.a.read_result("job")) << "a fenced replica wrote its result";
  EXPECT_TRUE(r.a.writable()) << "a lost lease is not a fault of the store";
  EXPECT_EQ(r.a.renew(milliseconds(10000)), std::vector<std::string>{"job"});
  EXPECT_TRUE(r.a.renew(milliseconds(10000)).empty()) << "a lost lease is reported once";

  auto second = r.b.claim(false, milliseconds(10000));
  ASSERT_TRUE(second);
  ASSERT_EQ(second->events.size(), 4u);  // queued, running, progress, requeued
  EXPECT_EQ(second->events[3].state().state(), pb::JOB_STATE_QUEUED);
  pb::Job running = second->job.info;
  running.set_state(pb::JOB_STATE_RUNNING);
  running.set_last_sequence(5);
  r.b.update_with_event(running, state_event("job", 5, pb::JOB_STATE_RUNNING));
  EXPECT_THROW(r.a.append_event(make_event("job", 6)), LeaseLost);
  pb::Job succeeded = running;
  succeeded.set_state(pb::JOB_STATE_SUCCEEDED);
  succeeded.set_last_sequence(6);
  r.b.finish_with_result(succeeded, state_event("job", 6, pb::JOB_STATE_SUCCEEDED), "B's result");
  EXPECT_EQ(*r.a.read_result("job"), "B's result");
  const auto events = r.a.events("job", 0);
  ASSERT_EQ(events.size(), 6u);
  for (size_t i = 0; i < events.size(); ++i) EXPECT_EQ(events[i].sequence(), static_cast<int64_t>(i + 1));
  EXPECT_TRUE(r.b.renew(milliseconds(10000)).empty()) << "an ended job holds no lease";
}

TEST(PostgresSharedQueue, RenewedLeasesHoldAndTheReportPolicyInterrupts) {
  TwoReplicas r;
  enqueue(r.a, "kept");
  enqueue(r.a, "dropped");
  ASSERT_TRUE(r.a.claim(false, milliseconds(600)));  // "kept"
  auto dropped = r.b.claim(false, milliseconds(600));
  ASSERT_TRUE(dropped);
  for (int i = 0; i < 6; ++i) {
    std::this_thread::sleep_for(milliseconds(200));
    EXPECT_TRUE(r.a.renew(milliseconds(600)).empty());
  }
  pb::JobError error;
  error.set_message("the replica died");
  const auto recovered = r.a.recover_expired(/*requeue=*/false, error);
  ASSERT_EQ(recovered.size(), 1u);
  EXPECT_EQ(recovered[0].job_id, "dropped");
  EXPECT_EQ(recovered[0].state, pb::JOB_STATE_INTERRUPTED);
  const auto info = r.a.load("dropped")->info;
  EXPECT_EQ(info.state(), pb::JOB_STATE_INTERRUPTED);
  EXPECT_EQ(info.error().message(), "the replica died");
  EXPECT_GT(info.finished_unix_ms(), 0);
  EXPECT_EQ(r.a.events("dropped", 0).back().state().state(), pb::JOB_STATE_INTERRUPTED);
}

// Notices: a queued job wakes every replica's workers, an event wakes its followers, a cancel
// request reaches the replica running the job.
TEST(PostgresSharedQueue, NoticesCrossReplicas) {
  TwoReplicas r;
  auto wait_for = [&](Notice::Kind kind, const std::string& id) {
    for (int i = 0; i < 20; ++i)
      for (const Notice& n : r.b.wait_notices(milliseconds(250)))
        if (n.kind == kind && n.job_id == id) return true;
    return false;
  };
  EXPECT_TRUE(wait_for(Notice::Kind::kResync, "")) << "the first call connects and says so";
  enqueue(r.a, "n1");
  EXPECT_TRUE(wait_for(Notice::Kind::kQueue, "light"));
  enqueue(r.a, "n2", 0, /*heavy=*/true);
  EXPECT_TRUE(wait_for(Notice::Kind::kQueue, "heavy"));
  auto claimed = r.a.claim(false, milliseconds(10000));
  ASSERT_TRUE(claimed);
  r.a.update_with_event(running_info(*claimed), state_event("n1", 2, pb::JOB_STATE_RUNNING));
  EXPECT_TRUE(wait_for(Notice::Kind::kEvent, "n1"));
  pb::JobError error;
  error.set_message("cancelled while queued");
  EXPECT_FALSE(r.b.cancel_queued("n1", error)) << "n1 is running: not cancelled as queued";
  r.b.request_cancel("n1");
  EXPECT_TRUE(wait_for(Notice::Kind::kCancel, "n1"));
  const auto cancelled = r.b.cancel_queued("n2", error);
  ASSERT_TRUE(cancelled);
  EXPECT_EQ(cancelled->state(), pb::JOB_STATE_CANCELLED);
  EXPECT_EQ(r.a.events("n2", 0).back().state().state(), pb::JOB_STATE_CANCELLED);
  EXPECT_EQ(r.a.events("n2", 0).back().sequence(), 2);
  EXPECT_FALSE(r.a.claim(true, milliseconds(10000))) << "a cancelled job is not claimed";
}

// Uploaded assets in the shared store: content-addressed, visible to every replica, and removed
// only when no job refers to them and they are old enough.
TEST(PostgresSharedAssets, AssetsAreSharedAndCollectedByReference) {
  TwoReplicas r;
  const std::string bytes("glTF\0binary\xff", 13);
  const std::string digest = sha256_hex(bytes);
  EXPECT_FALSE(r.b.has_asset(digest));
  EXPECT_FALSE(r.b.get_asset(digest));
  r.a.put_asset(digest, bytes);
  r.a.put_asset(digest, bytes);  // the same bytes again: no error, one row
  EXPECT_TRUE(r.b.has_asset(digest));
  EXPECT_EQ(*r.b.get_asset(digest), bytes);
  r.a.put_asset(sha256_hex("other"), "other");
  EXPECT_EQ(r.b.remove_unreferenced_assets({}, 3600), 0) << "young assets stay";
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_EQ(r.b.remove_unreferenced_assets({digest}, 0), 5) << "only the unreferenced one goes";
  EXPECT_TRUE(r.a.has_asset(digest));
  EXPECT_FALSE(r.a.has_asset(sha256_hex("other")));

  // An AssetStore over the shared store reads what another replica's put there.
  AssetStore local_a(test::temp_dir("a3d-assets-a")), local_b(test::temp_dir("a3d-assets-b"));
  local_a.set_shared(&r.a);
  local_b.set_shared(&r.b);
  bool present = true;
  const std::string uploaded = local_a.put("uploaded to A", &present);
  EXPECT_FALSE(present);
  EXPECT_TRUE(local_b.contains(uploaded));
  EXPECT_EQ(local_b.get(uploaded), "uploaded to A");
  EXPECT_EQ(local_b.put("uploaded to A", &present), uploaded);
  EXPECT_TRUE(present);
}

}  // namespace
}  // namespace a3d::server
