add_library(rinknav_config STATIC config.cpp)
target_include_directories(rinknav_config PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(rinknav_config PRIVATE nlohmann_json::nlohmann_json)
