add_subdirectory(fusion)

# Daemon logic without network I/O: routing, alignment, laps, recording (testable, replayable).
add_library(rinknav_core STATIC core/hub.cpp core/hub_decoders.cpp core/hub_outputs.cpp core/splits.cpp core/recorder.cpp
            core/file_saver.cpp)
target_include_directories(rinknav_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(rinknav_core PUBLIC rinknav_fusion rinknav_protocol rinknav_config spdlog::spdlog Threads::Threads)

# After the session: a recording replayed, smoothed and measured lap by lap (rinknav-analyze, /review).
add_library(rinknav_analysis STATIC analysis/smoother.cpp analysis/lap_review.cpp analysis/session_review.cpp analysis/session_catalog.cpp)
target_include_directories(rinknav_analysis PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(rinknav_analysis PUBLIC rinknav_core Threads::Threads PRIVATE nlohmann_json::nlohmann_json)

# Network shell (Asio; Beast only in net/http_server.cpp) and the daemon.
add_library(rinknav_net STATIC net/daemon.cpp net/http_server.cpp net/send_queue.cpp net/static_files.cpp net/mqtt_output.cpp)
target_include_directories(rinknav_net PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(rinknav_net PUBLIC rinknav_core rinknav_analysis Boost::headers Threads::Threads PkgConfig::MOSQUITTO)

add_executable(rinknavd main.cpp)
target_compile_definitions(rinknavd PRIVATE RINKNAV_DASHBOARD_DIR="${PROJECT_SOURCE_DIR}/clients/dashboard")
target_link_libraries(rinknavd PRIVATE rinknav_net)
