# The offline tool: moana track | eval | synth | calibrate. The commands are
# the moana_cli library (what the tests link); moana_main.cc only dispatches.
add_library(moana_cli STATIC track_command.cc calibrate_command.cc)
target_link_libraries(moana_cli PUBLIC moana::core opencv::imgcodecs)
add_library(moana::cli ALIAS moana_cli)
add_executable(moana moana_main.cc)
target_link_libraries(moana PRIVATE moana::cli moana::eval moana::synth moana::version)
