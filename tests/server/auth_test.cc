// Access tokens, site ownership of streams, and TLS (certificates made at
// test time with the openssl command).
#include <cstdlib>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::testing::HasSubstr;
using ::testing::SizeIs;

v1::OpenStream Open(const std::string& id, const std::string& site = "") {
  v1::OpenStream open;
  open.set_stream_id(id);
  open.set_site(site);
  open.set_frame_rate_hz(10);
  return open;
}

v1::Frame Frame(int f) {
  v1::Frame frame;
  frame.set_frame_index(f);
  frame.set_timestamp_us(f * 100000);
  v1::Detection* d = frame.add_detections();
  d->mutable_box()->set_left(100);
  d->mutable_box()->set_top(50);
  d->mutable_box()->set_width(20);
  d->mutable_box()->set_height(60);
  d->set_score(1);
  return frame;
}

server::ServerOptions TokenOptions() {
  server::ServerOptions options = TestOptions();
  options.site = "lobby";
  options.tokens = {{"tok-lobby", "lobby"}, {"tok-gate", "gate"}};
  return options;
}

TEST(AuthTest, EveryRpcNeedsAKnownToken) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(TokenOptions()));
  ASSERT_OK_AND_ASSIGN(auto none, t.Client());
  ASSERT_OK_AND_ASSIGN(auto wrong, t.Client("nope"));
  EXPECT_THAT(none->ListStreams(),
              StatusIs(absl::StatusCode::kUnauthenticated, HasSubstr("authorization")));
  EXPECT_THAT(wrong->ListStreams(),
              StatusIs(absl::StatusCode::kUnauthenticated, HasSubstr("unknown token")));
  EXPECT_THAT(none->OpenStream(Open("a")), StatusIs(absl::StatusCode::kUnauthenticated, ::testing::_));
  EXPECT_THAT(wrong->GetServerStatus(), StatusIs(absl::StatusCode::kUnauthenticated, ::testing::_));
  EXPECT_THAT(wrong->GetMetrics(), StatusIs(absl::StatusCode::kUnauthenticated, ::testing::_));
  ASSERT_OK_AND_ASSIGN(auto lobby, t.Client("tok-lobby"));
  EXPECT_OK(lobby->ListStreams().status());
}

TEST(AuthTest, AStreamBelongsToTheSiteOfItsToken) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(TokenOptions()));
  ASSERT_OK_AND_ASSIGN(auto lobby, t.Client("tok-lobby"));
  ASSERT_OK_AND_ASSIGN(auto gate, t.Client("tok-gate"));
  {
    ASSERT_OK_AND_ASSIGN(auto s, lobby->OpenStream(Open("cam1")));
    ASSERT_OK_AND_ASSIGN(v1::FrameResult r, s->Send(Frame(1)));
    EXPECT_FALSE(r.has_error()) << r.error().message();
    ASSERT_OK(s->Finish());
  }
  ASSERT_OK_AND_ASSIGN(v1::StreamInfo info, lobby->DescribeStream("cam1"));
  EXPECT_EQ(info.site(), "lobby");
  // Another site's token can neither see, resume, nor close it.
  EXPECT_THAT(gate->DescribeStream("cam1"),
              StatusIs(absl::StatusCode::kPermissionDenied, HasSubstr("another site")));
  EXPECT_THAT(gate->CloseStream("cam1"),
              StatusIs(absl::StatusCode::kPermissionDenied, ::testing::_));
  EXPECT_THAT(gate->OpenStream(Open("cam1")),
              StatusIs(absl::StatusCode::kPermissionDenied, HasSubstr("another site")));
  ASSERT_OK_AND_ASSIGN(std::vector<v1::StreamInfo> gate_list, gate->ListStreams());
  EXPECT_THAT(gate_list, SizeIs(0));
  // A token cannot open a stream for another site.
  EXPECT_THAT(gate->OpenStream(Open("cam2", "lobby")),
              StatusIs(absl::StatusCode::kPermissionDenied, HasSubstr("open.site")));
  // Its own streams work.
  ASSERT_OK_AND_ASSIGN(auto g, gate->OpenStream(Open("cam2", "gate")));
  ASSERT_OK(g->Send(Frame(1)).status());
  ASSERT_OK(g->Finish());
  ASSERT_OK_AND_ASSIGN(std::vector<v1::StreamInfo> lobby_list, lobby->ListStreams());
  ASSERT_THAT(lobby_list, SizeIs(1));
  EXPECT_EQ(lobby_list[0].stream_id(), "cam1");
  // The owner resumes.
  ASSERT_OK_AND_ASSIGN(auto again, lobby->OpenStream(Open("cam1")));
  EXPECT_TRUE(again->opened().resumed());
  EXPECT_EQ(again->opened().last_frame_index(), 1);
}

bool HaveOpenssl() { return std::system("openssl version > /dev/null 2>&1") == 0; }

// CA, server certificate for 127.0.0.1 / localhost, client certificate.
bool MakeCertificates(const std::string& dir) {
  const std::string cmd = absl::StrCat(
      "cd ", dir, " && ",
      "openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.crt -days 2 "
      "-subj /CN=moana-test-ca 2>/dev/null && ",
      "openssl req -newkey rsa:2048 -nodes -keyout server.key -out server.csr "
      "-subj /CN=localhost 2>/dev/null && ",
      "printf 'subjectAltName=DNS:localhost,IP:127.0.0.1\\n' > san.ext && ",
      "openssl x509 -req -in server.csr -CA ca.crt -CAkey ca.key -CAcreateserial "
      "-out server.crt -days 2 -extfile san.ext 2>/dev/null && ",
      "openssl req -newkey rsa:2048 -nodes -keyout client.key -out client.csr "
      "-subj /CN=moana-test-client 2>/dev/null && ",
      "openssl x509 -req -in client.csr -CA ca.crt -CAkey ca.key -CAcreateserial "
      "-out client.crt -days 2 2>/dev/null");
  return std::system(cmd.c_str()) == 0;
}

TEST(AuthTest, TlsWithClientCertificatesAndTokens) {
  if (!HaveOpenssl()) GTEST_SKIP() << "the openssl command is not installed";
  const std::string dir = TestDir("tls");
  ASSERT_TRUE(MakeCertificates(dir)) << "openssl failed in " << dir;
  server::ServerOptions options = TokenOptions();
  options.tls_cert_file = dir + "/server.crt";
  options.tls_key_file = dir + "/server.key";
  options.tls_client_ca_file = dir + "/ca.crt";
  options.tls_require_client_cert = true;
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));

  client::ClientOptions good;
  good.address = t.address;
  good.token = "tok-lobby";
  good.tls_root_ca_file = dir + "/ca.crt";
  good.tls_client_cert_file = dir + "/client.crt";
  good.tls_client_key_file = dir + "/client.key";
  good.rpc_timeout_s = 5;
  ASSERT_OK_AND_ASSIGN(auto c, client::TrackerClient::Connect(good));
  ASSERT_OK_AND_ASSIGN(auto s, c->OpenStream(Open("tls-cam")));
  for (int f = 1; f <= 3; ++f) {
    ASSERT_OK_AND_ASSIGN(v1::FrameResult r, s->Send(Frame(f)));
    EXPECT_FALSE(r.has_error());
  }
  ASSERT_OK(s->Finish());
  ASSERT_OK_AND_ASSIGN(std::vector<v1::StreamInfo> list, c->ListStreams());
  EXPECT_THAT(list, SizeIs(1));

  // TLS still needs the token.
  client::ClientOptions no_token = good;
  no_token.token = "";
  ASSERT_OK_AND_ASSIGN(auto nt, client::TrackerClient::Connect(no_token));
  EXPECT_THAT(nt->ListStreams(), StatusIs(absl::StatusCode::kUnauthenticated, ::testing::_));
  // Without a client certificate the handshake fails.
  client::ClientOptions no_cert = good;
  no_cert.tls_client_cert_file = no_cert.tls_client_key_file = "";
  ASSERT_OK_AND_ASSIGN(auto nc, client::TrackerClient::Connect(no_cert));
  EXPECT_THAT(nc->ListStreams(), StatusIs(absl::StatusCode::kUnavailable, ::testing::_));
  // A plaintext client cannot talk to the TLS port.
  client::ClientOptions plain;
  plain.address = t.address;
  plain.token = "tok-lobby";
  plain.rpc_timeout_s = 5;
  ASSERT_OK_AND_ASSIGN(auto p, client::TrackerClient::Connect(plain));
  EXPECT_THAT(p->ListStreams(), StatusIs(absl::StatusCode::kUnavailable, ::testing::_));
}

}  // namespace
}  // namespace moana::testing
