add_executable(rinknav-decode decode/main.cpp)
target_link_libraries(rinknav-decode PRIVATE rinknav_protocol nlohmann_json::nlohmann_json)

# The simulated arena (physics, phones, decoders): no I/O, shared by rinknav-sim and the bench.
add_library(rinknav_sim STATIC sim/arena.cpp)
target_include_directories(rinknav_sim PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(rinknav_sim PUBLIC rinknav_fusion rinknav_protocol rinknav_config)

# The one driver of a hub by the simulated arena in simulated time (the bench, the hub's tests).
add_library(rinknav_sim_hub STATIC sim/hub_driver.cpp)
target_link_libraries(rinknav_sim_hub PUBLIC rinknav_sim rinknav_core)

add_executable(rinknav-bench bench/main.cpp bench/holdout.cpp bench/load_daemon.cpp)
target_link_libraries(rinknav-bench PRIVATE rinknav_sim_hub rinknav_calibration rinknav_net nlohmann_json::nlohmann_json)

add_executable(rinknav-sim sim/main.cpp)
target_compile_definitions(rinknav-sim PRIVATE RINKNAV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(rinknav-sim PRIVATE rinknav_sim rinknav_core nlohmann_json::nlohmann_json Boost::headers Threads::Threads)

add_executable(rinknav-bridge bridge/main.cpp bridge/ammc_ws.cpp)
target_link_libraries(rinknav-bridge PRIVATE rinknav_core Boost::headers Threads::Threads)

add_executable(rinknav-watch watch/main.cpp)
target_link_libraries(rinknav-watch PRIVATE rinknav_protocol nlohmann_json::nlohmann_json Boost::headers Threads::Threads)

# The study's six-position calibration: no I/O, shared by rinknav-calibrate and the bench.
add_library(rinknav_calibration STATIC calibrate/six_position.cpp)
target_include_directories(rinknav_calibration PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(rinknav_calibration PUBLIC rinknav_protocol rinknav_config rinknav_fusion)

add_executable(rinknav-calibrate calibrate/main.cpp)
target_link_libraries(rinknav-calibrate PRIVATE rinknav_calibration nlohmann_json::nlohmann_json)

# The review page's files compiled in, for one self-contained report (--html).
set(REVIEW_PAGE_FILES review.html review.css review.js rink.js vendor/uplot/uPlot.iife.min.js vendor/uplot/uPlot.min.css)
list(TRANSFORM REVIEW_PAGE_FILES PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/dashboard/ OUTPUT_VARIABLE REVIEW_PAGE_PATHS)
list(JOIN REVIEW_PAGE_FILES "|" REVIEW_PAGE_FILES_ARG)
add_custom_command(
  OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/embedded_files.cpp
  COMMAND ${CMAKE_COMMAND} -DBASE=${CMAKE_CURRENT_SOURCE_DIR}/dashboard -DFILES=${REVIEW_PAGE_FILES_ARG}
          -DOUT=${CMAKE_CURRENT_BINARY_DIR}/embedded_files.cpp -P ${CMAKE_CURRENT_SOURCE_DIR}/analyze/embed_files.cmake
  DEPENDS ${REVIEW_PAGE_PATHS} ${CMAKE_CURRENT_SOURCE_DIR}/analyze/embed_files.cmake
  COMMENT "Embedding the review page in rinknav-analyze"
  VERBATIM)
add_executable(rinknav-analyze analyze/main.cpp analyze/html_report.cpp ${CMAKE_CURRENT_BINARY_DIR}/embedded_files.cpp)
target_link_libraries(rinknav-analyze PRIVATE rinknav_analysis)
