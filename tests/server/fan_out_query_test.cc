// One query, many sites: operators run one moana-server per site, and
// QueryAcrossSites asks them all at once. Two real servers with their own
// databases, each holding its own replayed stream, and a third address where
// nothing listens: each live site answers exactly what it answers alone, in
// the order given, and the dead one reports its error without hiding them.
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

class FanOutQueryTest : public CiDbTest {
 protected:
  FanOutQueryTest() : CiDbTest("fan_out") {}
};

std::vector<std::string> Keys(const std::vector<v1::TrackPoint>& points) {
  std::vector<std::string> out;
  for (const v1::TrackPoint& p : points) out.push_back(p.SerializeAsString());
  return out;
}

TEST_F(FanOutQueryTest, EverySiteAnswersAsAloneAndADeadOneDoesNotHideThem) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> a, StartWithDb());
  server::ServerOptions ob = TestOptions();
  ob.db_path = db_path_ + ".b";
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> b, server::MoanaServer::Start(ob));
  std::vector<std::unique_ptr<client::TrackerClient>> clients;
  const std::vector<server::MoanaServer*> servers = {a.get(), b.get()};
  for (server::MoanaServer* s : servers) {
    ASSERT_OK_AND_ASSIGN(auto c, Connect(*s));
    client::ReplayOptions replay;
    replay.stream_id = s == a.get() ? "cam-a" : "cam-b";
    replay.progress = false;
    ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq_, replay));
    ASSERT_EQ(r.frames_rejected, 0);
    ASSERT_OK(WaitClosedInStore(*s, replay.stream_id));
    clients.push_back(std::move(c));
  }
  const v1::QueryTrajectoriesRequest all;  // every stream of the site
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> alone_a, clients[0]->QueryAllPoints(all));
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> alone_b, clients[1]->QueryAllPoints(all));
  ASSERT_FALSE(alone_a.empty());
  ASSERT_FALSE(alone_b.empty());

  std::vector<client::ClientOptions> sites(3);
  sites[0].address = absl::StrCat("127.0.0.1:", a->port());
  sites[1].address = "127.0.0.1:1";  // nothing listens there
  sites[2].address = absl::StrCat("127.0.0.1:", b->port());
  for (client::ClientOptions& s : sites) s.rpc_timeout_s = 5;
  const std::vector<client::SiteAnswer> answers = client::QueryAcrossSites(sites, all);
  ASSERT_EQ(answers.size(), 3u);
  EXPECT_EQ(answers[0].address, sites[0].address);
  ASSERT_OK(answers[0].status);
  EXPECT_EQ(Keys(answers[0].points), Keys(alone_a));
  EXPECT_FALSE(answers[1].status.ok());
  EXPECT_TRUE(answers[1].points.empty());
  ASSERT_OK(answers[2].status);
  EXPECT_EQ(Keys(answers[2].points), Keys(alone_b));
  for (const v1::TrackPoint& p : answers[0].points) EXPECT_EQ(p.stream_id(), "cam-a");
  for (const v1::TrackPoint& p : answers[2].points) EXPECT_EQ(p.stream_id(), "cam-b");
}

}  // namespace
}  // namespace moana::testing
