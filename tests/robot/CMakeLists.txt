# Robot-link tests: unit (codec, maps, interface helpers) and simulated-hardware integration
# (driver against the in-process simulated robot over 127.0.0.1; mbpoll against the simulator).
handeye_add_test(robot_codec_test SOURCES codec_test.cpp LIBS handeye::modbus LABELS unit)
handeye_add_test(robot_map_test SOURCES register_map_test.cpp LIBS handeye::modbus LABELS unit)
handeye_add_test(robot_interface_test SOURCES robot_interface_test.cpp LIBS handeye::robot LABELS unit)
handeye_add_test(robot_modbus_driver_test SOURCES modbus_driver_test.cpp
                 LIBS handeye::modbus handeye::sim_robot LABELS integration)
handeye_add_test(robot_blocking_test SOURCES blocking_test.cpp
                 LIBS handeye::robot handeye::modbus handeye::sim_robot LABELS integration)
handeye_add_test(robot_mbpoll_test SOURCES mbpoll_test.cpp LIBS handeye::sim_robot LABELS integration)
add_dependencies(robot_mbpoll_test handeye-sim-robot)
handeye_add_test(robot_can_codec_test SOURCES can_codec_test.cpp LIBS handeye::can LABELS unit)
handeye_add_test(robot_can_driver_test SOURCES can_driver_test.cpp
                 LIBS handeye::can handeye::sim_robot LABELS integration)
