if(TARGET handeye_procedure AND TARGET handeye_sim_robot AND TARGET handeye_sim_camera AND TARGET handeye_modbus)
  handeye_add_test(procedure_tests
    SOURCES procedure_test.cpp adaptive_procedure_test.cpp
    LIBS handeye::procedure handeye_modbus handeye_sim_robot handeye_sim_camera
    LABELS integration)
endif()
# The service's request handling (who may do what) and its control keys, on a fake robot and
# camera that never block (fake_cell.hpp, shared with fuzz/fuzz_request.cpp).
if(TARGET handeye_service)
  handeye_add_test(daemon_tests
    SOURCES service_test.cpp export_command_test.cpp setup_config_test.cpp
    LIBS handeye::service handeye::io nlohmann_json::nlohmann_json
    LABELS unit)
endif()
