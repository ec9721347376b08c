# Simulated cell: a robot and a camera speaking the real protocols.
foreach(dir robot camera)
  if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt")
    add_subdirectory(${dir})
  endif()
endforeach()

# handeye-sim: robot and camera in one process (sim/cell).
if(TARGET handeye_sim_robot AND TARGET handeye_sim_camera)
  add_executable(handeye-sim cell/main.cpp cell/can_server.cpp)
  target_link_libraries(handeye-sim PRIVATE handeye_sim_robot handeye_sim_camera handeye_modbus handeye::io handeye::io_json CLI11::CLI11 spdlog::spdlog)
  handeye_set_warnings(handeye-sim)
  install(TARGETS handeye-sim RUNTIME DESTINATION bin)
endif()
