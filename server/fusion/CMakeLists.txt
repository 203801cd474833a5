# The estimator: no I/O, driven only by the timestamps it is given.
add_library(rinknav_fusion STATIC track.cpp clock_sync.cpp track_filter.cpp skater_ekf.cpp)
target_include_directories(rinknav_fusion PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(rinknav_fusion PUBLIC rinknav_config Eigen3::Eigen)
