# Install rules and the Debian package (CPack DEB) of the service.
#   cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX=/usr
#   cmake --build build && (cd build && cpack -G DEB)
#     -> build/moana-server_<version>_amd64.deb
# Paths follow GNUInstallDirs: with the prefix /usr the config goes to
# /etc/moana (the package's one conffile) and the units to
# /usr/lib/systemd/system; with another prefix (default /usr/local) they sit
# under it, and the units' ExecStart and --config point there.
include(GNUInstallDirs)

set(MOANA_BINDIR ${CMAKE_INSTALL_FULL_BINDIR})
set(MOANA_SYSCONFDIR ${CMAKE_INSTALL_FULL_SYSCONFDIR})
set(MOANA_DOCDIR ${CMAKE_INSTALL_FULL_DATAROOTDIR}/doc/moana-server)
# <prefix>/lib/systemd/system unless set: the default follows a later change
# of CMAKE_INSTALL_PREFIX in the same build dir (check-packaging.sh reconfigures
# an existing one with /usr), a value given with -D stays.
set(_unitdir_default "${CMAKE_INSTALL_PREFIX}/lib/systemd/system")
if(NOT DEFINED _MOANA_SYSTEMD_UNITDIR_DEFAULT AND
   MOANA_SYSTEMD_UNITDIR MATCHES "^(/usr/local|/usr)/lib/systemd/system$")
  # A cache from before this rule, holding the default of its prefix then.
  set(_MOANA_SYSTEMD_UNITDIR_DEFAULT "${MOANA_SYSTEMD_UNITDIR}")
endif()
if(NOT DEFINED MOANA_SYSTEMD_UNITDIR OR
   MOANA_SYSTEMD_UNITDIR STREQUAL "${_MOANA_SYSTEMD_UNITDIR_DEFAULT}")
  set(MOANA_SYSTEMD_UNITDIR "${_unitdir_default}" CACHE PATH
      "Where the systemd units are installed" FORCE)
endif()
set(_MOANA_SYSTEMD_UNITDIR_DEFAULT "${_unitdir_default}" CACHE INTERNAL "")

set(_gen ${PROJECT_BINARY_DIR}/deploy)
foreach(_unit moana-server.service moana-server@.service)
  configure_file(${PROJECT_SOURCE_DIR}/deploy/systemd/${_unit}.in ${_gen}/systemd/${_unit} @ONLY)
endforeach()
foreach(_script postinst prerm postrm)
  configure_file(${PROJECT_SOURCE_DIR}/deploy/debian/${_script}.in ${_gen}/debian/${_script}
                 @ONLY FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE
                 GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
endforeach()
file(WRITE ${_gen}/debian/conffiles "${MOANA_SYSCONFDIR}/moana/site.conf\n")
# Debian policy 12.7 and 12.1: the changelog and the manual pages (one per
# tool), compressed with gzip -9n (no name, no time stamp: the same bytes on
# every build).
set(_man_pages moana-server moana-client moana moana-backup)
# A native package (no Debian revision): changelog.gz, not changelog.Debian.gz.
set(_gzipped ${PROJECT_SOURCE_DIR}/deploy/debian/changelog=debian/changelog.gz)
foreach(_page ${_man_pages})
  list(APPEND _gzipped ${PROJECT_SOURCE_DIR}/deploy/man/${_page}.1=man/${_page}.1.gz)
endforeach()
file(MAKE_DIRECTORY ${_gen}/man)
foreach(_pair ${_gzipped})
  string(REPLACE "=" ";" _pair ${_pair})
  list(GET _pair 0 _from)
  list(GET _pair 1 _to)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${_from})
  execute_process(COMMAND gzip -9nc ${_from} OUTPUT_FILE ${_gen}/${_to} RESULT_VARIABLE _gzip_rc)
  if(NOT _gzip_rc EQUAL 0)
    message(FATAL_ERROR "gzip ${_from}: ${_gzip_rc}")
  endif()
endforeach()

install(TARGETS moana-server moana-client moana RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(PROGRAMS ${PROJECT_SOURCE_DIR}/deploy/moana-backup.sh
        DESTINATION ${CMAKE_INSTALL_BINDIR} RENAME moana-backup)
list(TRANSFORM _man_pages REPLACE "(.+)" "${_gen}/man/\\1.1.gz" OUTPUT_VARIABLE _man_files)
install(FILES ${_man_files} DESTINATION ${CMAKE_INSTALL_MANDIR}/man1)
install(FILES ${_gen}/systemd/moana-server.service ${_gen}/systemd/moana-server@.service
        DESTINATION ${MOANA_SYSTEMD_UNITDIR})
# The site config: 0640, as it holds tokens (postinst gives it group moana).
install(FILES ${PROJECT_SOURCE_DIR}/deploy/site.example.conf
        DESTINATION ${MOANA_SYSCONFDIR}/moana RENAME site.conf
        PERMISSIONS OWNER_READ OWNER_WRITE GROUP_READ)
install(FILES ${PROJECT_SOURCE_DIR}/README.md ${PROJECT_SOURCE_DIR}/BENCHMARKS.md
        ${PROJECT_SOURCE_DIR}/deploy/debian/copyright ${_gen}/debian/changelog.gz
        DESTINATION ${MOANA_DOCDIR})
# What lintian reports that is meant so (deploy/debian/lintian-overrides says why).
install(FILES ${PROJECT_SOURCE_DIR}/deploy/debian/lintian-overrides
        DESTINATION ${CMAKE_INSTALL_DATAROOTDIR}/lintian/overrides RENAME moana-server)
install(FILES ${PROJECT_SOURCE_DIR}/deploy/site.example.conf
        DESTINATION ${MOANA_DOCDIR}/examples)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/deploy/k8s ${PROJECT_SOURCE_DIR}/deploy/prometheus
        DESTINATION ${MOANA_DOCDIR}/examples OPTIONAL)

# --- CPack: one Debian package, moana-server_<version>_amd64.deb.
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME moana-server)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_VENDOR "MOANA")
set(CPACK_PACKAGE_CONTACT "MOANA maintainers <moana-maintainers@example.invalid>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY
    "MOANA online multi-object tracking server (gRPC, SQLite store, web API)")
# The extended description: lines under 80 columns (Debian policy 5.6.13).
string(JOIN "\n" CPACK_PACKAGE_DESCRIPTION
  "One moana-server per site tracks people in the frames of its static cameras:"
  "their clients stream frames and detections over gRPC and get track identities"
  "back. The server stores the trajectories in SQLite, keeps every stream's"
  "tracker state so that streams resume across restarts, and serves a read-only"
  "JSON API, Prometheus metrics and a trajectory viewer over HTTP."
  "."
  "The package has the server with its systemd units (Type=notify, watchdog), the"
  "client moana-client, the offline tracker and scorer moana, and moana-backup"
  "for online copies of a site's database.")
# The deb's files land where the units and the config above say.
set(CPACK_PACKAGING_INSTALL_PREFIX ${CMAKE_INSTALL_PREFIX})
set(CPACK_STRIP_FILES ON)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION net)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
# Beyond the shared libraries: the postinst's adduser, the backup's sqlite3.
set(CPACK_DEBIAN_PACKAGE_DEPENDS "adduser, sqlite3")
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
    ${_gen}/debian/conffiles ${_gen}/debian/postinst ${_gen}/debian/prerm
    ${_gen}/debian/postrm)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
if(NOT CMAKE_INSTALL_PREFIX STREQUAL "/usr")
  message(STATUS "moana: packaging with CMAKE_INSTALL_PREFIX=${CMAKE_INSTALL_PREFIX}; "
                 "a Debian package wants -DCMAKE_INSTALL_PREFIX=/usr")
endif()
include(CPack)
