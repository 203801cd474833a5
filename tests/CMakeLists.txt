find_package(Catch2 2 REQUIRED)
include(Catch)

# One Catch2 executable per area (STYLE.md §15); data and schema folders passed as defines so
# the tests run from any working directory and never need ../shared.
# REALTIME: the tests run on the wall clock (real daemons, sockets, paced streams), so they
# run alone (RUN_SERIAL), never beside the CPU-heavy benches. `--warn NoTests`: a test whose
# name the discovery mangles (a ';' splits it) matches nothing and fails instead of passing.
function(rinknav_test name)
  cmake_parse_arguments(T "REALTIME" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE
    RINKNAV_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
    RINKNAV_SCHEMA_DIR="${PROJECT_SOURCE_DIR}/protocol/schemas"
    RINKNAV_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    RINKNAV_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  target_link_libraries(${name} PRIVATE ${T_LIBS} nlohmann_json::nlohmann_json Catch2::Catch2WithMain)
  set(props "")
  if(T_REALTIME)
    set(props PROPERTIES RUN_SERIAL TRUE)
  endif()
  catch_discover_tests(${name} TEST_PREFIX "${name}: " EXTRA_ARGS --warn NoTests ${props})
endfunction()

rinknav_test(test_protocol
  SOURCES protocol/test_p3.cpp protocol/test_imu.cpp protocol/test_ammc.cpp protocol/test_messages.cpp
          protocol/test_recording.cpp protocol/test_bridge_hello.cpp
  LIBS rinknav_protocol)
rinknav_test(test_config SOURCES config/test_config.cpp LIBS rinknav_config)

# Golden files: rinknav-decode over each capture must print exactly the reviewed .chk output.
foreach(golden ambp3client/amb-short.out AMB_RC_Lap_Timer/session-2026-05-05.bin DISPEL/example.json)
  add_test(NAME "golden: ${golden}"
    COMMAND ${CMAKE_COMMAND} -DDECODE=$<TARGET_FILE:rinknav-decode>
      -DINPUT=${CMAKE_CURRENT_SOURCE_DIR}/data/${golden} -DEXPECTED=${CMAKE_CURRENT_SOURCE_DIR}/data/${golden}.chk
      -P ${CMAKE_CURRENT_SOURCE_DIR}/support/golden.cmake)
endforeach()

# Integration tests: the real daemon on loopback, on the wall clock (REALTIME: run serially).
rinknav_test(test_hub SOURCES server/test_hub.cpp server/test_hub_live.cpp server/test_splits.cpp server/test_utc_clock.cpp server/test_text_table.cpp
          server/test_file_saver.cpp LIBS rinknav_sim_hub rinknav_calibration)
rinknav_test(test_daemon REALTIME SOURCES server/test_daemon.cpp server/daemon_harness.cpp LIBS rinknav_protocol Boost::headers Threads::Threads PkgConfig::MOSQUITTO)
add_dependencies(test_daemon rinknavd rinknav-sim)
rinknav_test(test_net SOURCES server/test_send_queue.cpp LIBS rinknav_net)
rinknav_test(test_fusion SOURCES fusion/test_clock_sync.cpp fusion/test_parts.cpp fusion/test_pipeline.cpp fusion/test_ekf.cpp LIBS rinknav_fusion)

# The mutation list (scripts/mutate) in step with the code and the tests: every `from` found
# exactly once, every `tests` hint matching a test of this build.
find_program(PYTHON3 python3)
add_test(NAME "mutation list: every mutation still applies"
  COMMAND ${PYTHON3} ${PROJECT_SOURCE_DIR}/scripts/mutate.py --list ${CMAKE_BINARY_DIR})

# The coach dashboard in Debian's Chromium (playwright-core from tests/browser, installed by
# scripts/test): rinknavd + rinknav-sim on loopback, about 40 s.
find_program(NODE node)
add_test(NAME "browser: dashboard with rinknavd and rinknav-sim"
  COMMAND ${NODE} ${CMAKE_CURRENT_SOURCE_DIR}/browser/dashboard.mjs ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR})
set_tests_properties("browser: dashboard with rinknavd and rinknav-sim" PROPERTIES TIMEOUT 300 RUN_SERIAL TRUE)
# The coach's review: /review over the arena sessions and a fresh simulated one, and the
# self-contained report of rinknav-analyze --html offline; plots checked by their pixels. ~15 s.
add_test(NAME "browser: review of recorded sessions"
  COMMAND ${NODE} ${CMAKE_CURRENT_SOURCE_DIR}/browser/review.mjs ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR})
set_tests_properties("browser: review of recorded sessions" PROPERTIES TIMEOUT 300 RUN_SERIAL TRUE)

# Accuracy regression: the benchmark's quick scenarios (deterministic: seeded, simulated time),
# each bound about 20 % over the figure measured when it was last set, so that losing a fifth
# of the accuracy fails CI (the figures themselves are measured by rinknav-bench, README).
# Checks: position RMSE m, p95 m, speed RMSE m/s, worst distance error %. Measured 2026-12-22
# (the straights' mean along-track force fused; without it, in brackets). The distance is the
# counter's (output.distance_catch_up_s, 2 s), which at the end of a run still holds part of
# the last correction and at a joining phone's handover part of the loops' error; taken at
# once: training 0.05 %, joining phone 0.09 %:
#   training 0.49 / 1.02 / 0.173 / 0.18 (0.68 / 1.44 / 0.258 / 0.08)
#   race 0.72 / 1.43 / 0.210 / 0.30 (0.77 / 1.51 / 0.272 / 0.25)
#   joining phone 1.23 / 2.69 / 0.270 / 0.36 (1.28 / 2.77 / 0.309 / 0.11); since 2026-12-24, its
#   first straight's pace held from the first (start::under_way), 1.17 / 2.41 / 0.214 / 0.33
#   dead loops seed 5 0.65 / 1.32 / 0.174 / 0.32 (0.73 / 1.44 / 0.232 / 0.32)
# An estimator change that moves them re-measures them here, in the same commit.
add_test(NAME "bench: accuracy regression"
  COMMAND $<TARGET_FILE:rinknav-bench> accuracy --quick --only training --check 0.60,1.25,0.21,0.22)
# The race pattern: lane changes on the crossing straight, followed from the heading (with the
# heading-driven lane off: 2.08 m, p95 4.31 m).
add_test(NAME "bench: race accuracy regression"
  COMMAND $<TARGET_FILE:rinknav-bench> accuracy --quick --only race --check 0.85,1.65,0.25,0.37)
# A phone that joins a moving skater, placed by the curve's start or end in the gyro (without
# that and the gyro's station rate before the EKF: 3.27 m, p95 8.20 m, 0.87 m/s).
add_test(NAME "bench: joining phone accuracy regression"
  COMMAND $<TARGET_FILE:rinknav-bench> accuracy --quick --only joins --check 1.40,2.89,0.26,0.40)
# Dead loops, seed 5: a missed passing after the standing start leaves 23 s and 256 m without
# a loop (the loops filter took the next one to be half a lap back, and the EKF, 20 m unsure,
# weighed the straight against the curve's model: 6.35 m, a skater at 20.5 m and 14.5 %).
add_test(NAME "bench: dead loops after a missed passing regression"
  COMMAND $<TARGET_FILE:rinknav-bench> accuracy --only dead --seed 5 --check 0.80,1.60,0.22,0.42)

rinknav_test(test_bridge REALTIME SOURCES server/test_bridge.cpp server/daemon_harness.cpp LIBS rinknav_protocol Boost::headers Threads::Threads)
add_dependencies(test_bridge rinknavd rinknav-bridge rinknav-watch rinknav-bench rinknav-sim)

rinknav_test(test_tools SOURCES clients/test_tools.cpp server/test_review.cpp server/daemon_harness.cpp LIBS rinknav_analysis rinknav_config rinknav_protocol rinknav_sim Boost::headers Threads::Threads)
add_dependencies(test_tools rinknav-calibrate rinknav-analyze rinknav-sim)
