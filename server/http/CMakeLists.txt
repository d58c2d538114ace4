# moana::http: the web-facing result store. A read-only HTTP/JSON API over
# the trajectory store, the live update hub, /metrics and the browser viewer,
# on cpp-httplib inside moana-server. Sees moana::storage and core types only;
# moana::server wires it in (tracking results -> UpdateHub, options).

# The viewer and the OpenAPI document are compiled in (a .cc made from the
# files at build time), so that the binary serves them with nothing beside it.
set(_web_files index.html app.js view.js api.js style.css openapi.json)
set(_web_deps)
foreach(_f ${_web_files})
  list(APPEND _web_deps ${CMAKE_CURRENT_SOURCE_DIR}/web/${_f})
endforeach()
set(_web_cc ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cc)
add_custom_command(
  OUTPUT ${_web_cc}
  COMMAND ${CMAKE_COMMAND} -DOUT=${_web_cc} -DBASE=${CMAKE_CURRENT_SOURCE_DIR}/web
          "-DFILES=${_web_files}" -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_files.cmake
  DEPENDS ${_web_deps} ${CMAKE_CURRENT_SOURCE_DIR}/embed_files.cmake
  COMMENT "Embedding the web viewer"
  VERBATIM)

add_library(moana_http STATIC
  api.cc http_server.cc track_math.cc update_hub.cc ${_web_cc})
add_library(moana::http ALIAS moana_http)
target_include_directories(moana_http PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(moana_http
  PUBLIC moana::storage moana::core absl::status absl::statusor absl::strings absl::time
         absl::synchronization absl::span
  PRIVATE PkgConfig::CPP_HTTPLIB nlohmann_json::nlohmann_json Threads::Threads)
