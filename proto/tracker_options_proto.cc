#include "proto/tracker_options_proto.h"

#include <cctype>
#include <cstdint>
#include <variant>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/tracker/tracker_options.h"
#include "google/protobuf/descriptor.h"
#include "google/protobuf/message.h"

namespace moana::proto {
namespace {

using ::google::protobuf::Descriptor;
using ::google::protobuf::EnumValueDescriptor;
using ::google::protobuf::FieldDescriptor;
using ::google::protobuf::Message;
using ::google::protobuf::Reflection;

// The proto field of the table field `name` ("camera_check.boxes"): the
// message fields on the way in `path`, the scalar last. Null when absent.
const FieldDescriptor* FindPath(absl::string_view name, std::vector<const FieldDescriptor*>* path) {
  const Descriptor* d = v1::TrackerOptions::descriptor();
  const std::vector<std::string> parts = absl::StrSplit(name, '.');
  for (size_t i = 0; i < parts.size(); ++i) {
    const FieldDescriptor* f = d->FindFieldByName(parts[i]);
    if (f == nullptr || f->is_repeated()) return nullptr;
    if (i + 1 == parts.size()) {
      return f->cpp_type() == FieldDescriptor::CPPTYPE_MESSAGE ? nullptr : f;
    }
    if (f->cpp_type() != FieldDescriptor::CPPTYPE_MESSAGE) return nullptr;
    path->push_back(f);
    d = f->message_type();
  }
  return nullptr;
}

FieldDescriptor::CppType CppTypeOf(core::OptionType type) {
  switch (type) {
    case core::OptionType::kDouble: return FieldDescriptor::CPPTYPE_DOUBLE;
    case core::OptionType::kInt: return FieldDescriptor::CPPTYPE_INT32;
    case core::OptionType::kInt64: return FieldDescriptor::CPPTYPE_INT64;
    case core::OptionType::kUint64: return FieldDescriptor::CPPTYPE_UINT64;
    case core::OptionType::kBool: return FieldDescriptor::CPPTYPE_BOOL;
    case core::OptionType::kEnum: return FieldDescriptor::CPPTYPE_ENUM;
  }
  return FieldDescriptor::CPPTYPE_STRING;
}

// The proto enumerator of the table word `word` of field `f`: the field's
// name in capitals, "_", the word in capitals (occlusion_policy "coast" is
// OCCLUSION_POLICY_COAST).
std::string EnumValueName(const FieldDescriptor& f, absl::string_view word) {
  return absl::AsciiStrToUpper(absl::StrCat(f.name(), "_", word));
}

// The table field's proto counterpart, when it has one of the same type.
const FieldDescriptor* Counterpart(const core::OptionField& t,
                                   std::vector<const FieldDescriptor*>* path) {
  const FieldDescriptor* f = FindPath(t.name, path);
  if (f == nullptr || f->cpp_type() != CppTypeOf(t.type)) return nullptr;
  if (t.type == core::OptionType::kEnum) {
    for (const char* w : t.words) {
      if (f->enum_type()->FindValueByName(EnumValueName(*f, w)) == nullptr) return nullptr;
    }
  }
  return f;
}

void CollectProtoLeaves(const Descriptor* d, const std::string& prefix,
                        std::vector<std::string>* out) {
  for (int i = 0; i < d->field_count(); ++i) {
    const FieldDescriptor* f = d->field(i);
    const std::string name = prefix + f->name();
    if (f->cpp_type() == FieldDescriptor::CPPTYPE_MESSAGE && !f->is_repeated()) {
      CollectProtoLeaves(f->message_type(), name + ".", out);
    } else {
      out->push_back(name);
    }
  }
}

}  // namespace

v1::TrackerOptions TrackerOptionsToProto(const core::TrackerOptions& options) {
  v1::TrackerOptions p;
  for (const core::OptionField& t : core::TrackerOptionFields()) {
    if (t.origin != core::OptionOrigin::kUser) continue;
    std::vector<const FieldDescriptor*> path;
    const FieldDescriptor* f = Counterpart(t, &path);
    if (f == nullptr) continue;  // the completeness test fails then
    Message* m = &p;
    for (const FieldDescriptor* step : path) m = m->GetReflection()->MutableMessage(m, step);
    const Reflection* r = m->GetReflection();
    const core::OptionValue v = t.get(options);
    switch (t.type) {
      case core::OptionType::kDouble: r->SetDouble(m, f, std::get<double>(v)); break;
      case core::OptionType::kInt:
        r->SetInt32(m, f, static_cast<int32_t>(std::get<int64_t>(v)));
        break;
      case core::OptionType::kInt64: r->SetInt64(m, f, std::get<int64_t>(v)); break;
      case core::OptionType::kUint64: r->SetUInt64(m, f, std::get<uint64_t>(v)); break;
      case core::OptionType::kBool: r->SetBool(m, f, std::get<bool>(v)); break;
      case core::OptionType::kEnum: {
        const EnumValueDescriptor* e = f->enum_type()->FindValueByName(
            EnumValueName(*f, core::FormatOptionValue(t, v)));
        if (e != nullptr) r->SetEnum(m, f, e);
        break;
      }
    }
  }
  return p;
}

absl::Status ApplyTrackerOptionsProto(const v1::TrackerOptions& proto, absl::string_view prefix,
                                      core::TrackerOptions* options) {
  for (const core::OptionField& t : core::TrackerOptionFields()) {
    if (t.origin != core::OptionOrigin::kUser) continue;
    std::vector<const FieldDescriptor*> path;
    const FieldDescriptor* f = Counterpart(t, &path);
    if (f == nullptr) continue;
    const Message* m = &proto;
    bool present = true;
    for (const FieldDescriptor* step : path) {
      if (!m->GetReflection()->HasField(*m, step)) {
        present = false;
        break;
      }
      m = &m->GetReflection()->GetMessage(*m, step);
    }
    const Reflection* r = m->GetReflection();
    if (!present || (f->has_presence() && !r->HasField(*m, f))) continue;
    core::OptionValue v;
    switch (t.type) {
      case core::OptionType::kDouble: v = r->GetDouble(*m, f); break;
      case core::OptionType::kInt: v = static_cast<int64_t>(r->GetInt32(*m, f)); break;
      case core::OptionType::kInt64: v = r->GetInt64(*m, f); break;
      case core::OptionType::kUint64: v = r->GetUInt64(*m, f); break;
      case core::OptionType::kBool: v = r->GetBool(*m, f); break;
      case core::OptionType::kEnum: {
        const int number = r->GetEnumValue(*m, f);
        if (number == 0) continue;  // *_UNSPECIFIED: absent
        int64_t index = -1;
        for (size_t i = 0; i < t.words.size(); ++i) {
          const EnumValueDescriptor* e =
              f->enum_type()->FindValueByName(EnumValueName(*f, t.words[i]));
          if (e != nullptr && e->number() == number) index = static_cast<int64_t>(i);
        }
        if (index < 0) {
          return absl::InvalidArgumentError(
              absl::StrCat(prefix, t.name, ": unknown value ", number));
        }
        v = index;
        break;
      }
    }
    absl::Status st = core::CheckOptionBounds(t, v, prefix);
    if (!st.ok()) return st;
    t.set(*options, v);
  }
  return absl::OkStatus();
}

std::vector<std::string> TableFieldsMissingFromProto() {
  std::vector<std::string> missing;
  for (const core::OptionField& t : core::TrackerOptionFields()) {
    if (t.origin != core::OptionOrigin::kUser) continue;
    std::vector<const FieldDescriptor*> path;
    if (Counterpart(t, &path) == nullptr) missing.push_back(t.name);
  }
  return missing;
}

std::vector<std::string> ProtoFieldsMissingFromTable() {
  std::vector<std::string> leaves, missing;
  CollectProtoLeaves(v1::TrackerOptions::descriptor(), "", &leaves);
  for (const std::string& name : leaves) {
    const core::OptionField* t = core::FindTrackerOption(name);
    if (t == nullptr || t->origin != core::OptionOrigin::kUser) missing.push_back(name);
  }
  return missing;
}

}  // namespace moana::proto
