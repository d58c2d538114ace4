# moana_module(<name> [DEPS <targets>...])
# Declares the library target of one folder from every *.cc in it, aliased
# moana::<name>. A folder with no sources yet gives an INTERFACE target, so the
# build stays green while a module is being written.
function(moana_module name)
  cmake_parse_arguments(ARG "" "" "DEPS" ${ARGN})
  file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
  list(FILTER _sources EXCLUDE REGEX "_(test|bench|main)\\.cc$")
  if(_sources)
    add_library(moana_${name} STATIC ${_sources})
    target_include_directories(moana_${name} PUBLIC ${PROJECT_SOURCE_DIR})
    target_link_libraries(moana_${name} PUBLIC ${ARG_DEPS})
  else()
    add_library(moana_${name} INTERFACE)
    target_include_directories(moana_${name} INTERFACE ${PROJECT_SOURCE_DIR})
    target_link_libraries(moana_${name} INTERFACE ${ARG_DEPS})
  endif()
  add_library(moana::${name} ALIAS moana_${name})
endfunction()
