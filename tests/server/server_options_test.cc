// Server options, the config file (including deploy/site.example.conf),
// the proto -> core option conversion and the Prometheus page.
#include <climits>
#include <filesystem>
#include <iterator>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "client/tracker_client.h"
#include "core/common/args.h"
#include "server/convert.h"
#include "server/metrics.h"
#include "server/server_options.h"
#include "tests/testing/status_matchers.h"

namespace moana::server {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

TEST(ServerOptionsTest, DefaultsAreValidAndListenOnLoopback) {
  ServerOptions options;
  EXPECT_OK(options.Validate());
  EXPECT_EQ(options.listen_address.rfind("127.0.0.1:", 0), 0u);
  EXPECT_TRUE(options.tokens.empty());
}

TEST(ServerOptionsTest, ValidateNamesTheField) {
  ServerOptions o;
  o.max_streams = 0;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("max_streams")));
  o = ServerOptions();
  o.tls_cert_file = "x.crt";
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("tls_key_file")));
  o = ServerOptions();
  o.tracker_defaults.tau_s = -2;
  EXPECT_THAT(o.Validate(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("tracker_defaults")));
}

TEST(ServerOptionsTest, ReducedDecodeIsReadAndValidated) {
  ServerOptions o;
  ASSERT_OK(ApplyConfigText("reduced_decode = 4\nreduced_decode_min_ratio = 0.5\n", "r.conf", &o));
  EXPECT_EQ(o.reduced_decode, 4);
  EXPECT_DOUBLE_EQ(o.reduced_decode_min_ratio, 0.5);
  EXPECT_OK(o.Validate());
  o.reduced_decode = 3;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument,
                                     HasSubstr("reduced_decode: 3: must be 1, 2, 4 or 8")));
  o.reduced_decode = 2;
  o.reduced_decode_min_ratio = 0;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument,
                                     HasSubstr("reduced_decode_min_ratio")));
}

TEST(ServerOptionsTest, DbQueryTimeLimitIsReadAndValidated) {
  ServerOptions o;
  EXPECT_EQ(o.db_query_time_limit_s, 2);
  ASSERT_OK(ApplyConfigText("db_query_time_limit_s = 0.25\n", "q.conf", &o));
  EXPECT_DOUBLE_EQ(o.db_query_time_limit_s, 0.25);
  EXPECT_OK(o.Validate());
  o.db_query_time_limit_s = -1;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument,
                                     HasSubstr("db_query_time_limit_s")));
  EXPECT_THAT(ApplyConfigText("db_query_time_limit_s = soon\n", "q.conf", &o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("db_query_time_limit_s")));
}

TEST(ServerOptionsTest, DbMaxQueueMbIsReadAndValidated) {
  ServerOptions o;
  EXPECT_EQ(o.db_max_queue_mb, 256);
  ASSERT_OK(ApplyConfigText("db_max_queue_mb = 16\n", "q.conf", &o));
  EXPECT_EQ(o.db_max_queue_mb, 16);
  EXPECT_OK(o.Validate());
  o.db_max_queue_mb = 0;
  EXPECT_THAT(o.Validate(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("db_max_queue_mb")));
  EXPECT_THAT(ApplyConfigText("db_max_queue_mb = lots\n", "q.conf", &o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("db_max_queue_mb")));
}

TEST(ServerOptionsTest, ConfigTextSetsEveryKey) {
  ServerOptions o;
  ASSERT_OK(ApplyConfigText(
      "# comment\n"
      "site = gate\nlisten = 0.0.0.0:6000\ntoken = s3cret\ntoken = lobby:other  # inline\n"
      "max_streams = 7\nmax_frame_bytes = 1000\nmax_detections = 9\nidle_timeout_s = 1.5\n"
      "worker_threads = 3\nshutdown_deadline_s = 2\nmetrics_port = 9464\n"
      "tracker.tau-s = 0.4\ntracker.mode = no-reid\n",
      "test.conf", &o));
  EXPECT_EQ(o.site, "gate");
  EXPECT_EQ(o.listen_address, "0.0.0.0:6000");
  EXPECT_EQ(o.tokens.at("s3cret"), "gate");
  EXPECT_EQ(o.tokens.at("other"), "lobby");
  EXPECT_EQ(o.max_streams, 7);
  EXPECT_EQ(o.max_frame_bytes, 1000);
  EXPECT_EQ(o.max_detections, 9);
  EXPECT_DOUBLE_EQ(o.idle_timeout_s, 1.5);
  EXPECT_EQ(o.worker_threads, 3);
  EXPECT_EQ(o.metrics_port, 9464);
  EXPECT_DOUBLE_EQ(o.tracker_defaults.tau_s, 0.4);
  EXPECT_FALSE(o.tracker_defaults.reidentification);
  EXPECT_OK(o.Validate());
}

TEST(ServerOptionsTest, WebApiKeysAreReadAndChecked) {
  ServerOptions o;
  EXPECT_FALSE(o.HttpEnabled()) << "a library user opens no web port by default";
  ASSERT_OK(ApplyConfigText("http_listen = 0.0.0.0:8081\nhttp_threads = 8\n"
                            "http_max_live_clients = 3\nlive_buffer_updates = 100\n"
                            "web_root = /srv/web\nhttp_cors_origin = https://a.example\n"
                            "http_cors_origin = https://b.example\n",
                            "site.conf", &o));
  EXPECT_TRUE(o.HttpEnabled());
  EXPECT_EQ(o.http_listen_address, "0.0.0.0:8081");
  EXPECT_EQ(o.http_threads, 8);
  EXPECT_EQ(o.http_max_live_clients, 3);
  EXPECT_EQ(o.live_buffer_updates, 100);
  EXPECT_EQ(o.web_root, "/srv/web");
  EXPECT_THAT(o.http_cors_origins, ::testing::ElementsAre("https://a.example", "https://b.example"));
  EXPECT_OK(o.Validate());
  o.http_max_live_clients = 8;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument,
                                     HasSubstr("http_max_live_clients")))
      << "live clients must leave workers for queries";
  o = ServerOptions();
  o.http_listen_address = "8080";
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument,
                                     HasSubstr("http_listen_address")));
  o.http_listen_address = "off";
  EXPECT_FALSE(o.HttpEnabled());
  EXPECT_OK(o.Validate());
}

TEST(ServerOptionsTest, ConfigErrorsNameFileLineAndKey) {
  ServerOptions o;
  EXPECT_THAT(ApplyConfigText("site = a\nbogus = 1\n", "x.conf", &o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("x.conf:2: unknown key 'bogus'")));
  EXPECT_THAT(ApplyConfigText("max_streams = many\n", "x.conf", &o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("x.conf:1: key 'max_streams'")));
  EXPECT_THAT(ApplyConfigText("just words\n", "x.conf", &o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("x.conf:1")));
  EXPECT_THAT(ApplyConfigFile("/nonexistent/site.conf", &o),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("/nonexistent/site.conf")));
}

TEST(ServerOptionsTest, FlagsSetTheSameFieldsAsConfigKeys) {
  const char* argv[] = {"--site", "gate", "--listen", "0.0.0.0:6000", "--token", "s3cret,lobby:other",
                        "--max-streams-per-site", "99999999999", "--idle-timeout", "1.5",
                        "--workers", "3", "--db", "/tmp/x.db", "--snapshot-every", "10",
                        "--close-streams-on-shutdown", "--cors-origin", "https://a.example,,b"};
  common::Args args;
  ASSERT_OK(args.Parse(static_cast<int>(std::size(argv)), argv, {"close-streams-on-shutdown"}));
  ServerOptions o;
  ASSERT_OK(ApplyServerFlags(args, &o));
  EXPECT_OK(args.CheckAllUsed());
  EXPECT_EQ(o.site, "gate");
  EXPECT_EQ(o.listen_address, "0.0.0.0:6000");
  EXPECT_EQ(o.tokens.at("s3cret"), "gate") << "a token without a site is the --site's";
  EXPECT_EQ(o.tokens.at("other"), "lobby");
  EXPECT_EQ(o.max_streams_per_site, INT32_MAX) << "clamped, not truncated";
  EXPECT_DOUBLE_EQ(o.idle_timeout_s, 1.5);
  EXPECT_EQ(o.worker_threads, 3);
  EXPECT_EQ(o.db_path, "/tmp/x.db");
  EXPECT_EQ(o.snapshot_interval_frames, 10);
  EXPECT_TRUE(o.close_streams_on_shutdown);
  EXPECT_THAT(o.http_cors_origins, ::testing::ElementsAre("https://a.example", "b"));

  const char* bad[] = {"--max-streams", "many"};
  common::Args bad_args;
  ASSERT_OK(bad_args.Parse(2, bad));
  EXPECT_THAT(ApplyServerFlags(bad_args, &o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("max-streams")));
}

TEST(ServerOptionsTest, TheExampleSiteConfigIsValid) {
  ServerOptions o;
  const std::string path =
      (std::filesystem::path(__FILE__).parent_path() / "../../deploy/site.example.conf").string();
  ASSERT_OK(ApplyConfigFile(path, &o));
  EXPECT_OK(o.Validate());
  EXPECT_EQ(o.listen_address.rfind("127.0.0.1:", 0), 0u);
}

TEST(ConvertTest, AbsentOptionsKeepDefaultsAndPresentOnesWin) {
  core::TrackerOptions defaults;
  defaults.tau_s = 0.5;  // a server default
  core::TrackerOptions o = defaults;
  v1::TrackerOptions p;
  p.set_confirm_hits(5);
  p.mutable_appearance()->set_use_gradient(true);
  p.mutable_kalman()->set_size_sigma(0.2);
  ASSERT_OK(ApplyProtoTrackerOptions(p, &o));
  EXPECT_EQ(o.tau_s, 0.5);
  EXPECT_EQ(o.confirm_hits, 5);
  EXPECT_TRUE(o.appearance.use_gradient);
  EXPECT_EQ(o.kalman.size_sigma, 0.2);
  EXPECT_EQ(o.tau_p_m, defaults.tau_p_m);
}

TEST(ConvertTest, ClientProtoRoundTripsEveryField) {
  core::TrackerOptions a;
  a.tau_p_m = 1.25;
  a.seed = 99;
  a.use_appearance = false;
  a.appearance.representation = core::AppearanceOptions::Representation::kHistogram;
  a.appearance.tau_lbp = 12;
  a.properties.min_samples = 7;
  a.kalman.acceleration_sigma = 0.7;
  a.max_targets = 11;
  core::TrackerOptions b;
  ASSERT_OK(ApplyProtoTrackerOptions(client::TrackerOptionsToProto(a), &b));
  EXPECT_EQ(b.tau_p_m, 1.25);
  EXPECT_EQ(b.seed, 99u);
  EXPECT_FALSE(b.use_appearance);
  EXPECT_EQ(b.appearance.representation, core::AppearanceOptions::Representation::kHistogram);
  EXPECT_EQ(b.appearance.tau_lbp, 12);
  EXPECT_EQ(b.properties.min_samples, 7);
  EXPECT_EQ(b.kalman.acceleration_sigma, 0.7);
  EXPECT_EQ(b.max_targets, 11);
}

TEST(ConvertTest, TimestampsOfWholeMicrosecondPeriodsAreExact) {
  for (int f = 1; f < 1000; ++f) {
    EXPECT_EQ(TimestampSeconds(static_cast<int64_t>(f) * 40000), f / 25.0) << f;
    EXPECT_EQ(TimestampSeconds(static_cast<int64_t>(f) * 100000), f / 10.0) << f;
  }
}

TEST(MetricsTest, PrometheusPageHasCountersHistogramAndErrors) {
  Metrics m;
  m.RecordFrame(0.0015);
  m.RecordFrame(0.04);
  m.RecordFrame(5);
  m.RecordError(absl::StatusCode::kInvalidArgument);
  m.RecordStreamOpened();
  const std::string page = m.RenderPrometheus(2, 1);
  EXPECT_THAT(page, HasSubstr("moana_streams_open 2\n"));
  EXPECT_THAT(page, HasSubstr("moana_streams_attached 1\n"));
  EXPECT_THAT(page, HasSubstr("moana_streams_opened_total 1\n"));
  EXPECT_THAT(page, HasSubstr("moana_frames_total 3\n"));
  EXPECT_THAT(page, HasSubstr("moana_step_latency_seconds_bucket{le=\"0.001\"} 0\n"));
  EXPECT_THAT(page, HasSubstr("moana_step_latency_seconds_bucket{le=\"0.002\"} 1\n"));
  EXPECT_THAT(page, HasSubstr("moana_step_latency_seconds_bucket{le=\"0.05\"} 2\n"));
  EXPECT_THAT(page, HasSubstr("moana_step_latency_seconds_bucket{le=\"2\"} 2\n"));
  EXPECT_THAT(page, HasSubstr("moana_step_latency_seconds_bucket{le=\"+Inf\"} 3\n"));
  EXPECT_THAT(page, HasSubstr("moana_errors_total{code=\"INVALID_ARGUMENT\"} 1\n"));
  EXPECT_THAT(page, HasSubstr("# TYPE moana_step_latency_seconds histogram"));
}

}  // namespace
}  // namespace moana::server
