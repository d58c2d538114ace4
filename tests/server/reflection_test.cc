// Server reflection (grpc.reflection.v1alpha.ServerReflection, what grpcurl
// and grpc_cli use): it lists moana.v1.TrackerService beside health and
// reflection, and serves the file that defines it, identical to the one
// compiled into the server.
//
// Debian 12's libgrpc++-dev (1.51) ships the reflection service but neither
// reflection.proto's generated headers nor ProtoReflectionDescriptorDatabase
// (a grpc++ test utility). The messages' descriptors are, however, in the
// generated pool (libgrpc++_reflection registers them), so the test builds
// its requests through protobuf reflection and calls the service with
// GenericStub: the bytes on the wire are those a real client sends.
#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "google/protobuf/descriptor.h"
#include "google/protobuf/descriptor.pb.h"
#include "google/protobuf/dynamic_message.h"
#include "google/protobuf/message.h"
#include "grpcpp/generic/generic_stub.h"
#include "gtest/gtest.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::google::protobuf::Descriptor;
using ::google::protobuf::DescriptorPool;
using ::google::protobuf::FieldDescriptor;
using ::google::protobuf::Message;
using ::testing::Contains;

constexpr char kMethod[] = "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo";

// One ServerReflectionInfo call: a request, its response, over one stream.
class ReflectionCall {
 public:
  explicit ReflectionCall(const std::string& address)
      : stub_(grpc::CreateChannel(address, grpc::InsecureChannelCredentials())) {
    const DescriptorPool* pool = DescriptorPool::generated_pool();
    request_type_ = pool->FindMessageTypeByName("grpc.reflection.v1alpha.ServerReflectionRequest");
    response_type_ =
        pool->FindMessageTypeByName("grpc.reflection.v1alpha.ServerReflectionResponse");
    if (request_type_ == nullptr || response_type_ == nullptr) return;
    ctx_.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    call_ = stub_.PrepareCall(&ctx_, kMethod, &cq_);
    call_->StartCall(Tag(1));
    started_ = Await(1);
  }

  ~ReflectionCall() {
    if (call_ != nullptr) {
      ctx_.TryCancel();
      grpc::Status status;
      call_->Finish(&status, Tag(9));
      Await(9);
    }
    cq_.Shutdown();
    void* tag;
    bool ok;
    while (cq_.Next(&tag, &ok)) {
    }
  }

  // Whether the messages are known and the call started.
  bool ready() const { return started_; }

  // A request with one string field of the oneof set.
  std::unique_ptr<Message> NewRequest(const std::string& field, const std::string& value) {
    std::unique_ptr<Message> m(factory_.GetPrototype(request_type_)->New());
    const FieldDescriptor* f = request_type_->FindFieldByName(field);
    if (f != nullptr) m->GetReflection()->SetString(m.get(), f, value);
    return m;
  }

  // Sends `request` and returns the response (null when the call failed).
  std::unique_ptr<Message> Ask(const Message& request) {
    grpc::Slice out(request.SerializeAsString());
    grpc::ByteBuffer request_bytes(&out, 1);
    call_->Write(request_bytes, Tag(2));
    if (!Await(2)) return nullptr;
    grpc::ByteBuffer response_bytes;
    call_->Read(&response_bytes, Tag(3));
    if (!Await(3)) return nullptr;
    grpc::Slice in;
    if (!response_bytes.DumpToSingleSlice(&in).ok()) return nullptr;
    std::unique_ptr<Message> response(factory_.GetPrototype(response_type_)->New());
    if (!response->ParseFromArray(in.begin(), static_cast<int>(in.size()))) return nullptr;
    return response;
  }

  grpc::Status Finish() {
    call_->WritesDone(Tag(4));
    Await(4);
    grpc::Status status;
    call_->Finish(&status, Tag(5));
    Await(5);
    call_.reset();
    return status;
  }

 private:
  static void* Tag(intptr_t i) { return reinterpret_cast<void*>(i); }
  bool Await(intptr_t want) {
    void* tag = nullptr;
    bool ok = false;
    return cq_.Next(&tag, &ok) && tag == Tag(want) && ok;
  }

  grpc::GenericStub stub_;
  grpc::ClientContext ctx_;
  grpc::CompletionQueue cq_;
  std::unique_ptr<grpc::GenericClientAsyncReaderWriter> call_;
  google::protobuf::DynamicMessageFactory factory_;
  const Descriptor* request_type_ = nullptr;
  const Descriptor* response_type_ = nullptr;
  bool started_ = false;
};

// The sub-message `field` of `m` (its default instance when unset).
const Message& Sub(const Message& m, const std::string& field) {
  const FieldDescriptor* f = m.GetDescriptor()->FindFieldByName(field);
  return m.GetReflection()->GetMessage(m, f);
}

bool Has(const Message& m, const std::string& field) {
  const FieldDescriptor* f = m.GetDescriptor()->FindFieldByName(field);
  return f != nullptr && m.GetReflection()->HasField(m, f);
}

TEST(ReflectionTest, ListsTheTrackerServiceAndServesItsDefinition) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer());
  ReflectionCall call(t.address);
  ASSERT_TRUE(call.ready()) << "the reflection messages are not in the generated pool, or the "
                               "call could not start";

  // list_services: "*" -> list_services_response.service[].name
  std::unique_ptr<Message> listed = call.Ask(*call.NewRequest("list_services", "*"));
  ASSERT_NE(listed, nullptr);
  ASSERT_TRUE(Has(*listed, "list_services_response")) << listed->DebugString();
  const Message& list = Sub(*listed, "list_services_response");
  const FieldDescriptor* service_field = list.GetDescriptor()->FindFieldByName("service");
  std::vector<std::string> names;
  for (int i = 0; i < list.GetReflection()->FieldSize(list, service_field); ++i) {
    const Message& service = list.GetReflection()->GetRepeatedMessage(list, service_field, i);
    names.push_back(service.GetReflection()->GetString(
        service, service.GetDescriptor()->FindFieldByName("name")));
  }
  EXPECT_THAT(names, Contains(v1::TrackerService::service_full_name()));
  EXPECT_THAT(names, Contains("moana.v1.TrackerService"));
  EXPECT_THAT(names, Contains("grpc.health.v1.Health"));
  EXPECT_THAT(names, Contains("grpc.reflection.v1alpha.ServerReflection"));
  // Every moana.v1 service the proto defines is listed.
  const google::protobuf::FileDescriptor* compiled = v1::TrackRequest::descriptor()->file();
  for (int i = 0; i < compiled->service_count(); ++i) {
    EXPECT_THAT(names, Contains(compiled->service(i)->full_name()));
  }

  // file_containing_symbol: the file defining the service, as the server
  // was compiled with it; rebuilt here, it describes the same methods.
  std::unique_ptr<Message> file_reply =
      call.Ask(*call.NewRequest("file_containing_symbol", "moana.v1.TrackerService"));
  ASSERT_NE(file_reply, nullptr);
  ASSERT_TRUE(Has(*file_reply, "file_descriptor_response")) << file_reply->DebugString();
  const Message& files = Sub(*file_reply, "file_descriptor_response");
  const FieldDescriptor* protos = files.GetDescriptor()->FindFieldByName("file_descriptor_proto");
  DescriptorPool pool;
  google::protobuf::FileDescriptorProto tracker_file;
  for (int i = 0; i < files.GetReflection()->FieldSize(files, protos); ++i) {
    google::protobuf::FileDescriptorProto p;
    ASSERT_TRUE(p.ParseFromString(files.GetReflection()->GetRepeatedString(files, protos, i)));
    if (p.name() == compiled->name()) tracker_file = p;
  }
  google::protobuf::FileDescriptorProto expected;
  compiled->CopyTo(&expected);
  ASSERT_EQ(tracker_file.name(), compiled->name()) << "the reply lacks " << compiled->name();
  EXPECT_EQ(tracker_file.SerializeAsString(), expected.SerializeAsString());
  const google::protobuf::FileDescriptor* rebuilt = pool.BuildFile(tracker_file);
  ASSERT_NE(rebuilt, nullptr);
  const google::protobuf::ServiceDescriptor* service =
      pool.FindServiceByName("moana.v1.TrackerService");
  ASSERT_NE(service, nullptr);
  const google::protobuf::MethodDescriptor* track = service->FindMethodByName("Track");
  ASSERT_NE(track, nullptr);
  EXPECT_TRUE(track->client_streaming());
  EXPECT_TRUE(track->server_streaming());
  EXPECT_EQ(track->input_type()->full_name(), "moana.v1.TrackRequest");
  EXPECT_EQ(track->output_type()->full_name(), "moana.v1.TrackResponse");
  const google::protobuf::ServiceDescriptor* compiled_service =
      compiled->FindServiceByName("TrackerService");
  ASSERT_NE(compiled_service, nullptr);
  ASSERT_EQ(service->method_count(), compiled_service->method_count());
  for (int i = 0; i < service->method_count(); ++i) {
    EXPECT_EQ(service->method(i)->name(), compiled_service->method(i)->name());
  }

  // An unknown symbol: error_response with NOT_FOUND, and the stream goes on.
  std::unique_ptr<Message> unknown =
      call.Ask(*call.NewRequest("file_containing_symbol", "moana.v1.NoSuchService"));
  ASSERT_NE(unknown, nullptr);
  ASSERT_TRUE(Has(*unknown, "error_response")) << unknown->DebugString();
  const Message& error = Sub(*unknown, "error_response");
  EXPECT_EQ(error.GetReflection()->GetInt32(error,
                                             error.GetDescriptor()->FindFieldByName("error_code")),
            static_cast<int>(grpc::StatusCode::NOT_FOUND));

  const grpc::Status status = call.Finish();
  EXPECT_TRUE(status.ok()) << status.error_message();
}

}  // namespace
}  // namespace moana::testing
