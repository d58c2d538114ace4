// Every RPC of moana.v1.TrackerService called with the bad inputs its proto
// comment documents, in process on 127.0.0.1:0 with a database and two
// sites: each answer has the documented canonical code and a message naming
// the field (or the value) at fault.
#include <cmath>
#include <filesystem>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/status_util.h"
#include "core/mot/mot_io.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::testing::HasSubstr;

class RpcErrorsTest : public CiDbTest {
 protected:
  RpcErrorsTest() : CiDbTest("rpc_errors") {}

  v1::OpenStream MakeOpen(const std::string& id) const {
    v1::OpenStream open;
    open.set_stream_id(id);
    open.set_frame_rate_hz(seq_.info.frame_rate);
    return open;
  }

};

v1::QueryTrajectoriesRequest Query(const std::string& stream_id) {
  v1::QueryTrajectoriesRequest q;
  q.set_stream_id(stream_id);
  return q;
}

// One bad call and what the proto says it gets.
struct BadCall {
  std::string what;
  std::function<absl::Status()> call;
  absl::StatusCode code;
  std::string names;  // a substring the message must contain: the field or value
};

template <typename T>
absl::Status StatusOf(const absl::StatusOr<T>& r) {
  return r.status();
}

TEST_F(RpcErrorsTest, EveryRpcAnswersItsDocumentedBadInputsWithItsCodeNamingTheField) {
  server::ServerOptions options = TestOptions();
  options.tokens = {{"token-a", "site-a"}, {"token-b", "site-b"}};
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, StartWithDb(options));
  ASSERT_OK_AND_ASSIGN(auto a, Connect(*s, "token-a"));
  ASSERT_OK_AND_ASSIGN(auto b, Connect(*s, "token-b"));
  ASSERT_OK_AND_ASSIGN(auto anonymous, Connect(*s, ""));
  // A stored stream of site a with tracks, and a live one.
  client::ReplayOptions replay;
  replay.stream_id = "stored-a";
  replay.send_images = false;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*a, seq_, replay));
  ASSERT_FALSE(r.points.empty());
  const int64_t track = r.points[0].track_id();
  ASSERT_OK(WaitClosedInStore(*s, "stored-a"));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> live, a->OpenStream(MakeOpen("live-a")));

  const std::string malformed = "a/b";
  std::vector<BadCall> table;
  auto add = [&table](std::string what, std::function<absl::Status()> call, absl::StatusCode code,
                      std::string names) {
    table.push_back({std::move(what), std::move(call), code, std::move(names)});
  };
  using Code = absl::StatusCode;

  // Track: a bad first message finishes the call.
  add("Track: first message is a frame", [&] {
        grpc::ClientContext ctx;
        ctx.AddMetadata("authorization", "Bearer token-a");
        auto call = a->stub().Track(&ctx);
        v1::TrackRequest req;
        req.mutable_frame()->set_frame_index(1);
        call->Write(req);
        v1::TrackResponse resp;
        while (call->Read(&resp)) {
        }
        return client::FromGrpcStatus(call->Finish());
      }, Code::kInvalidArgument, "'open'");
  auto open_with = [&](std::function<void(v1::OpenStream*)> change) {
    return [&a, this, change] {
      v1::OpenStream open = MakeOpen("new-a");
      change(&open);
      return StatusOf(a->OpenStream(open));
    };
  };
  add("Track: malformed open.stream_id",
      open_with([&](v1::OpenStream* o) { o->set_stream_id(malformed); }), Code::kInvalidArgument,
      "open.stream_id");
  add("Track: empty open.stream_id", open_with([](v1::OpenStream* o) { o->clear_stream_id(); }),
      Code::kInvalidArgument, "open.stream_id");
  add("Track: open.frame_rate_hz 0", open_with([](v1::OpenStream* o) { o->set_frame_rate_hz(0); }),
      Code::kInvalidArgument, "open.frame_rate_hz");
  add("Track: open.image_width without height",
      open_with([](v1::OpenStream* o) { o->set_image_width(320); }), Code::kInvalidArgument,
      "open.image_width");
  add("Track: unparsable open.calibration",
      open_with([](v1::OpenStream* o) { o->set_calibration("moana-camera v1\ngarbage\n"); }),
      Code::kInvalidArgument, "open.calibration");
  add("Track: bad open.options",
      open_with([](v1::OpenStream* o) { o->mutable_options()->set_tau_s(-1); }),
      Code::kInvalidArgument, "open.options");
  add("Track: open.site not the token's",
      open_with([](v1::OpenStream* o) { o->set_site("site-b"); }), Code::kPermissionDenied,
      "open.site");
  add("Track: another site's live stream", [&] { return StatusOf(b->OpenStream(MakeOpen("live-a"))); },
      Code::kPermissionDenied, "live-a");
  add("Track: a stream attached to another call",
      [&] { return StatusOf(a->OpenStream(MakeOpen("live-a"))); }, Code::kAborted, "live-a");
  add("Track: a second open", [&] {
        absl::StatusOr<std::unique_ptr<client::TrackStream>> st = a->OpenStream(MakeOpen("twice-a"));
        if (!st.ok()) return st.status();
        v1::TrackRequest req;
        *req.mutable_open() = MakeOpen("twice-a");
        return StatusOf((*st)->SendRaw(req));
      }, Code::kInvalidArgument, "open");
  add("Track: a message with neither open nor frame", [&] {
        absl::StatusOr<std::unique_ptr<client::TrackStream>> st = a->OpenStream(MakeOpen("empty-a"));
        if (!st.ok()) return st.status();
        return StatusOf((*st)->SendRaw(v1::TrackRequest()));
      }, Code::kInvalidArgument, "'frame'");

  // DescribeStream and CloseStream.
  for (const bool close : {false, true}) {
    const std::string rpc = close ? "CloseStream" : "DescribeStream";
    auto call = [&a, &b, close](bool other_site, const std::string& id) {
      client::TrackerClient& c = other_site ? *b : *a;
      return close ? StatusOf(c.CloseStream(id)) : StatusOf(c.DescribeStream(id));
    };
    add(rpc + ": malformed stream_id", [=] { return call(false, malformed); },
        Code::kInvalidArgument, "stream_id");
    add(rpc + ": empty stream_id", [=] { return call(false, ""); }, Code::kInvalidArgument,
        "stream_id");
    add(rpc + ": unknown stream", [=] { return call(false, "nope"); }, Code::kNotFound, "nope");
    add(rpc + ": another site's stream", [=] { return call(true, "live-a"); },
        Code::kPermissionDenied, "live-a");
  }

  // QueryTrajectories.
  auto query = [&](std::function<void(v1::QueryTrajectoriesRequest*)> change,
                   client::TrackerClient* c = nullptr) {
    return [&a, c, change] {
      v1::QueryTrajectoriesRequest q = Query("stored-a");
      change(&q);
      return StatusOf((c != nullptr ? *c : *a).QueryTrajectories(q));
    };
  };
  add("QueryTrajectories: malformed stream_id",
      query([&](auto* q) { q->set_stream_id(malformed); }), Code::kInvalidArgument, "stream_id");
  add("QueryTrajectories: end before start", query([](auto* q) {
        q->set_start_timestamp_us(500);
        q->set_end_timestamp_us(100);
      }), Code::kInvalidArgument, "end_timestamp_us");
  add("QueryTrajectories: rect min > max", query([](auto* q) {
        q->mutable_rect()->set_min_x_m(2);
        q->mutable_rect()->set_max_x_m(1);
      }), Code::kInvalidArgument, "rect");
  add("QueryTrajectories: rect not finite",
      query([](auto* q) { q->mutable_rect()->set_max_y_m(std::nan("")); }),
      Code::kInvalidArgument, "rect");
  add("QueryTrajectories: polygon of 2 vertices", query([](auto* q) {
        q->add_polygon()->set_x_m(1);
        q->add_polygon()->set_x_m(2);
      }), Code::kInvalidArgument, "polygon");
  add("QueryTrajectories: track_id 0", query([](auto* q) { q->set_track_id(0); }),
      Code::kInvalidArgument, "track_id");
  add("QueryTrajectories: page_size -1", query([](auto* q) { q->set_page_size(-1); }),
      Code::kInvalidArgument, "page_size");
  add("QueryTrajectories: page_size 10001", query([](auto* q) { q->set_page_size(10001); }),
      Code::kInvalidArgument, "page_size");
  add("QueryTrajectories: bad page_token", query([](auto* q) { q->set_page_token("nope"); }),
      Code::kInvalidArgument, "page_token");
  add("QueryTrajectories: unknown stream", query([](auto* q) { q->set_stream_id("nope"); }),
      Code::kNotFound, "nope");
  add("QueryTrajectories: unknown track", query([](auto* q) { q->set_track_id(999999); }),
      Code::kNotFound, "999999");
  add("QueryTrajectories: unknown track in every stream", query([](auto* q) {
        q->clear_stream_id();
        q->set_track_id(999999);
      }), Code::kNotFound, "999999");
  add("QueryTrajectories: another site's stream", query([](auto*) {}, b.get()),
      Code::kPermissionDenied, "stored-a");

  // GetTrack, TracksActiveAt, GetGallery.
  add("GetTrack: malformed stream_id", [&] { return StatusOf(a->GetTrack(malformed, 1)); },
      Code::kInvalidArgument, "stream_id");
  add("GetTrack: track_id 0", [&] { return StatusOf(a->GetTrack("stored-a", 0)); },
      Code::kInvalidArgument, "track_id");
  add("GetTrack: unknown stream", [&] { return StatusOf(a->GetTrack("nope", 1)); },
      Code::kNotFound, "nope");
  add("GetTrack: unknown track", [&] { return StatusOf(a->GetTrack("stored-a", 999999)); },
      Code::kNotFound, "999999");
  add("GetTrack: another site's stream", [&] { return StatusOf(b->GetTrack("stored-a", track)); },
      Code::kPermissionDenied, "stored-a");
  add("TracksActiveAt: malformed stream_id",
      [&] { return StatusOf(a->TracksActiveAt(malformed, 0)); }, Code::kInvalidArgument,
      "stream_id");
  add("TracksActiveAt: unknown stream", [&] { return StatusOf(a->TracksActiveAt("nope", 0)); },
      Code::kNotFound, "nope");
  add("TracksActiveAt: another site's stream",
      [&] { return StatusOf(b->TracksActiveAt("stored-a", 0)); }, Code::kPermissionDenied,
      "stored-a");
  add("GetGallery: malformed stream_id", [&] { return StatusOf(a->GetGallery(malformed, 1)); },
      Code::kInvalidArgument, "stream_id");
  add("GetGallery: track_id 0", [&] { return StatusOf(a->GetGallery("stored-a", 0)); },
      Code::kInvalidArgument, "track_id");
  add("GetGallery: unknown stream", [&] { return StatusOf(a->GetGallery("nope", 1)); },
      Code::kNotFound, "nope");
  add("GetGallery: unknown track", [&] { return StatusOf(a->GetGallery("stored-a", 999999)); },
      Code::kNotFound, "999999");
  add("GetGallery: another site's stream",
      [&] { return StatusOf(b->GetGallery("stored-a", track)); }, Code::kPermissionDenied,
      "stored-a");

  // Every RPC without a token.
  client::TrackerClient& n = *anonymous;
  add("Track without a token", [&] { return StatusOf(n.OpenStream(MakeOpen("x"))); },
      Code::kUnauthenticated, "authorization");
  add("ListStreams without a token", [&] { return StatusOf(n.ListStreams()); },
      Code::kUnauthenticated, "authorization");
  add("DescribeStream without a token", [&] { return StatusOf(n.DescribeStream("live-a")); },
      Code::kUnauthenticated, "authorization");
  add("CloseStream without a token", [&] { return StatusOf(n.CloseStream("live-a")); },
      Code::kUnauthenticated, "authorization");
  add("GetServerStatus without a token", [&] { return StatusOf(n.GetServerStatus()); },
      Code::kUnauthenticated, "authorization");
  add("GetMetrics without a token", [&] { return StatusOf(n.GetMetrics()); },
      Code::kUnauthenticated, "authorization");
  add("QueryTrajectories without a token",
      [&] { return StatusOf(n.QueryTrajectories(Query("stored-a"))); }, Code::kUnauthenticated,
      "authorization");
  add("GetTrack without a token", [&] { return StatusOf(n.GetTrack("stored-a", track)); },
      Code::kUnauthenticated, "authorization");
  add("TracksActiveAt without a token", [&] { return StatusOf(n.TracksActiveAt("stored-a", 0)); },
      Code::kUnauthenticated, "authorization");
  add("GetGallery without a token", [&] { return StatusOf(n.GetGallery("stored-a", track)); },
      Code::kUnauthenticated, "authorization");

  for (const BadCall& row : table) {
    EXPECT_THAT(row.call(), StatusIs(row.code, HasSubstr(row.names))) << row.what;
  }
  // The good calls still work after all that.
  EXPECT_OK(a->GetGallery("stored-a", track).status());
  EXPECT_OK(a->DescribeStream("live-a").status());
  EXPECT_OK(live->Finish());
}

// An error quotes client input cut to 64 bytes with its length: a 9000-byte
// stream id or page token echoed whole would make a trailer over gRPC's 8 KB
// metadata limit, and the caller would see RESOURCE_EXHAUSTED instead.
TEST_F(RpcErrorsTest, AnInputOfManyKilobytesIsQuotedCutWithItsLength) {
  server::ServerOptions options = TestOptions();
  options.tokens = {{"token-a", "site-a"}};
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, StartWithDb(options));
  ASSERT_OK_AND_ASSIGN(auto a, Connect(*s, "token-a"));
  client::ReplayOptions replay;
  replay.stream_id = "stored-a";
  replay.send_images = false;
  ASSERT_OK(client::ReplaySequence(*a, seq_, replay).status());
  ASSERT_OK(WaitClosedInStore(*s, "stored-a"));

  const std::string big(9000, 'x');
  const auto quoted = [](const std::string& field, absl::StatusCode code) {
    return StatusIs(code, ::testing::AllOf(HasSubstr(field), HasSubstr("...' (9000 bytes)"),
                                           ::testing::Not(HasSubstr(std::string(65, 'x')))));
  };
  const absl::StatusCode kInvalid = absl::StatusCode::kInvalidArgument;
  EXPECT_THAT(a->DescribeStream(big), quoted("stream_id", kInvalid));
  EXPECT_THAT(a->CloseStream(big), quoted("stream_id", kInvalid));
  EXPECT_THAT(a->QueryTrajectories(Query(big)), quoted("stream_id", kInvalid));
  EXPECT_THAT(a->GetTrack(big, 1), quoted("stream_id", kInvalid));
  EXPECT_THAT(a->TracksActiveAt(big, 0), quoted("stream_id", kInvalid));
  EXPECT_THAT(a->GetGallery(big, 1), quoted("stream_id", kInvalid));
  v1::QueryTrajectoriesRequest q = Query("stored-a");
  q.set_page_token(big);
  EXPECT_THAT(a->QueryTrajectories(q), quoted("page_token", kInvalid));
  EXPECT_THAT(a->OpenStream(MakeOpen(big)), quoted("open.stream_id", kInvalid));
  v1::OpenStream open = MakeOpen("new-a");
  open.set_site(big);
  EXPECT_THAT(a->OpenStream(open), quoted("open.site", absl::StatusCode::kPermissionDenied));
  // Bytes that are not text are escaped.
  EXPECT_THAT(a->DescribeStream(std::string("a\nb\0c", 5)),
              StatusIs(kInvalid, HasSubstr("'a\\nb\\x00")));
  // The calibration's parser quotes the line or word it refuses, cut too.
  const auto cut = [](const std::string& field) {
    return StatusIs(absl::StatusCode::kInvalidArgument,
                    ::testing::AllOf(HasSubstr(field), HasSubstr(" bytes)"),
                                     ::testing::Not(HasSubstr(std::string(65, 'x')))));
  };
  for (const std::string& calibration :
       {absl::StrCat("moana-camera", big, "\n"),
        absl::StrCat("moana-camera v1\nimage_size ", big, "\n"),
        absl::StrCat("moana-camera v1\nimage_size 640 480\nprojection ", big, "\n"),
        absl::StrCat("moana-camera v1\nimage_size 640 480\n1 ", big, "\n"),
        absl::StrCat("moana-camera v1\nimage_size 640 480\n", big, "\n"),
        absl::StrCat("moana-camera v1\nimage_size 640 480\nprojection\n1 ", big, "\n"),
        absl::StrCat("moana-camera v1\nimage_size 640 480\nprojection\n1 2 3 4 5 6 7 8 9 10 11 12\n",
                     big, " 1\n")}) {
    open = MakeOpen("new-a");
    open.set_calibration(calibration);
    EXPECT_THAT(a->OpenStream(open), cut("open.calibration"));
  }
}

// The backstop: a message over 1 KB, whatever its origin, is cut before it
// goes into the trailer, keeping its code.
TEST(ToGrpcStatusTest, AMessageOverOneKilobyteIsCutKeepingTheCode) {
  const grpc::Status cut = server::ToGrpcStatus(absl::InvalidArgumentError(std::string(9000, 'y')));
  EXPECT_EQ(cut.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_LE(cut.error_message().size(), server::kMaxStatusMessageBytes + 64);
  EXPECT_THAT(cut.error_message(), HasSubstr("(message of 9000 bytes cut)"));
  const grpc::Status kept = server::ToGrpcStatus(absl::NotFoundError(std::string(1024, 'y')));
  EXPECT_EQ(kept.error_message(), std::string(1024, 'y'));
}

// Region queries take a simple polygon: crossing edges, zero area, repeated
// vertices and too many vertices are refused naming polygon.
TEST_F(RpcErrorsTest, APolygonThatIsNotSimpleIsRefusedNamingTheField) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, StartWithDb());
  ASSERT_OK_AND_ASSIGN(auto c, Connect(*s, ""));
  client::ReplayOptions replay;
  replay.stream_id = "ground";
  replay.send_images = false;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq_, replay));
  ASSERT_TRUE(r.has_camera);
  ASSERT_OK(WaitClosedInStore(*s, "ground"));

  auto with = [](std::vector<std::pair<double, double>> vertices) {
    v1::QueryTrajectoriesRequest q = Query("ground");
    for (const auto& [x, y] : vertices) {
      v1::GroundVertex* v = q.add_polygon();
      v->set_x_m(x);
      v->set_y_m(y);
    }
    return q;
  };
  struct Case {
    std::string what;
    v1::QueryTrajectoriesRequest query;
    std::string names;
  };
  std::vector<std::pair<double, double>> many;
  for (int i = 0; i < 1001; ++i) {
    many.push_back({100 * std::cos(2 * M_PI * i / 1001), 100 * std::sin(2 * M_PI * i / 1001)});
  }
  const std::vector<Case> bad = {
      {"a bow tie", with({{-100, -100}, {100, 100}, {100, -100}, {-100, 100}}), "cross"},
      {"collinear vertices", with({{0, 0}, {1, 1}, {2, 2}}), "zero area"},
      {"a repeated vertex", with({{0, 0}, {0, 0}, {10, 0}, {0, 10}}), "repeats"},
      {"an edge folding back", with({{0, 0}, {10, 0}, {5, 0}, {5, 10}}), "not a simple polygon"},
      {"a vertex touching an edge",
       with({{0, 0}, {10, 0}, {10, 10}, {5, 0}, {0, 10}}), "not a simple polygon"},
      {"1001 vertices", with(many), "1001 vertices"},
  };
  for (const Case& k : bad) {
    EXPECT_THAT(c->QueryTrajectories(k.query),
                StatusIs(absl::StatusCode::kInvalidArgument,
                         ::testing::AllOf(HasSubstr("polygon"), HasSubstr(k.names))))
        << k.what;
  }
  // A simple polygon, either winding, concave or not, of up to 1000 vertices.
  many.pop_back();
  EXPECT_OK(c->QueryTrajectories(with(many)).status());
  EXPECT_OK(c->QueryTrajectories(with({{-1e3, -1e3}, {1e3, -1e3}, {1e3, 1e3}, {-1e3, 1e3}})).status());
  EXPECT_OK(c->QueryTrajectories(with({{-1e3, 1e3}, {1e3, 1e3}, {0, 0}, {1e3, -1e3}, {-1e3, -1e3}}))
                .status());
}

// A truncated JPEG decodes (libjpeg fills the rest with grey) and would be
// tracked as a valid frame: it is rejected, naming frame.image.
TEST_F(RpcErrorsTest, ATruncatedImageIsRejectedAndTheStreamGoesOn) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s,
                       server::MoanaServer::Start(TestOptions()));
  ASSERT_OK_AND_ASSIGN(auto c, Connect(*s, ""));
  v1::OpenStream open = MakeOpen("cut");
  open.set_image_width(seq_.info.im_width);
  open.set_image_height(seq_.info.im_height);
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> stream, c->OpenStream(open));
  const std::string jpeg = ReadAll(core::FramePath(seq_, 1));
  ASSERT_GT(jpeg.size(), 1000u);
  v1::Frame frame;
  frame.set_frame_index(1);
  frame.set_timestamp_us(0);
  frame.set_image(jpeg.substr(0, jpeg.size() * 2 / 3));
  ASSERT_OK_AND_ASSIGN(v1::FrameResult cut, stream->Send(frame));
  ASSERT_TRUE(cut.has_error());
  EXPECT_EQ(cut.error().code(), static_cast<int>(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(cut.error().message(), HasSubstr("frame.image"));
  EXPECT_THAT(cut.error().message(), HasSubstr("truncated"));
  frame.set_image(jpeg);
  ASSERT_OK_AND_ASSIGN(v1::FrameResult whole, stream->Send(frame));
  EXPECT_FALSE(whole.has_error()) << whole.error().message();
  EXPECT_OK(stream->Finish());
}

// On a server without tokens a stream still belongs to the server's site:
// an open naming another site is refused, as it is with tokens.
TEST_F(RpcErrorsTest, AnOpenNamingAnotherSiteIsRefusedWithoutTokensToo) {
  server::ServerOptions options = TestOptions();
  options.site = "lobby";
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, server::MoanaServer::Start(options));
  ASSERT_OK_AND_ASSIGN(auto c, Connect(*s, ""));
  v1::OpenStream open = MakeOpen("elsewhere");
  open.set_site("gate");
  EXPECT_THAT(c->OpenStream(open),
              StatusIs(absl::StatusCode::kPermissionDenied,
                       ::testing::AllOf(HasSubstr("open.site 'gate'"), HasSubstr("lobby"))));
  open.set_site("lobby");
  EXPECT_OK(c->OpenStream(open).status());
}

}  // namespace
}  // namespace moana::testing
