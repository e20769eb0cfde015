// The URScript program of rgc::UrRtdeRobot (docs/hardware.md, "The control program").
#include <cstdio>
#include <string>

#include "rgc/robots/ur_rtde_robot.hpp"

namespace rgc {

std::string ur_control_script(const UrRtdeConfig& c) {
  // Registers from register_base: int b = counter (watchdog kick), int b+1 = command kind
  // (rgc::CommandKind: 0 Stop, 1 SpeedL, 2 SpeedJ; 3 zero the F/T sensor, once, arm held; < 0 ends the
  // program), double b..b+5 = twist
  // [m/s, rad/s] or joint speeds [rad/s], double b+6 = acceleration; output int b = the last
  // counter value the program saw (the acknowledgement the host times its round trip with).
  // One iteration of the loop is one controller step: speedl / speedj with t = get_steptime()
  // return after one step, the Stop branch ends with sync().
  char header[512];
  std::snprintf(header, sizeof header,
                "def rgc_control():\n"
                "  # rgc::UrRtdeRobot's control program (docs/hardware.md): speedl / speedj / stopl from\n"
                "  # the input registers, one loop iteration per controller step; stops the arm when the\n"
                "  # host's counter has not changed for RGC_WATCHDOG_S, or when the host asks (kind < 0).\n"
                "  RGC_COUNTER_REG = %d\n"
                "  RGC_KIND_REG = %d\n"
                "  RGC_FLOAT_REG = %d\n"
                "  RGC_ACK_REG = %d\n"
                "  RGC_WATCHDOG_S = %.6g\n"
                "  RGC_STOP_ACC = %.6g\n",
                c.register_base, c.register_base + 1, c.register_base, c.register_base, c.watchdog_timeout_s,
                c.stop_acceleration);
  std::string s = header;
  s +=
      "  textmsg(\"rgc_control: started\")\n"
      "  last = read_input_integer_register(RGC_COUNTER_REG)\n"
      "  silent = 0.0\n"
      "  stopped = False\n"
      "  zeroed = False\n"
      "  running = True\n"
      "  while running:\n"
      "    counter = read_input_integer_register(RGC_COUNTER_REG)\n"
      "    if counter != last:\n"
      "      last = counter\n"
      "      silent = 0.0\n"
      "    else:\n"
      "      silent = silent + get_steptime()\n"
      "    end\n"
      "    write_output_integer_register(RGC_ACK_REG, last)\n"
      "    kind = read_input_integer_register(RGC_KIND_REG)\n"
      "    acc = read_input_float_register(RGC_FLOAT_REG + 6)\n"
      "    if silent > RGC_WATCHDOG_S:\n"
      "      textmsg(\"rgc_control: watchdog, host silent [s]: \", silent)\n"
      "      running = False\n"
      "    elif kind < 0:\n"
      "      running = False\n"
      "    elif kind == 1:\n"
      "      xd = [read_input_float_register(RGC_FLOAT_REG), read_input_float_register(RGC_FLOAT_REG + 1), "
      "read_input_float_register(RGC_FLOAT_REG + 2), read_input_float_register(RGC_FLOAT_REG + 3), "
      "read_input_float_register(RGC_FLOAT_REG + 4), read_input_float_register(RGC_FLOAT_REG + 5)]\n"
      "      speedl(xd, acc, get_steptime())\n"
      "      stopped = False\n"
      "      zeroed = False\n"
      "    elif kind == 2:\n"
      "      qd = [read_input_float_register(RGC_FLOAT_REG), read_input_float_register(RGC_FLOAT_REG + 1), "
      "read_input_float_register(RGC_FLOAT_REG + 2), read_input_float_register(RGC_FLOAT_REG + 3), "
      "read_input_float_register(RGC_FLOAT_REG + 4), read_input_float_register(RGC_FLOAT_REG + 5)]\n"
      "      speedj(qd, acc, get_steptime())\n"
      "      stopped = False\n"
      "      zeroed = False\n"
      "    elif kind == 3:\n"
      "      if not stopped:\n"
      "        stopl(acc)\n"
      "        stopped = True\n"
      "      end\n"
      "      if not zeroed:\n"
      "        zero_ftsensor()\n"
      "        zeroed = True\n"
      "      end\n"
      "      sync()\n"
      "    else:\n"
      "      if not stopped:\n"
      "        stopl(acc)\n"
      "        stopped = True\n"
      "      end\n"
      "      zeroed = False\n"
      "      sync()\n"
      "    end\n"
      "  end\n"
      "  stopl(RGC_STOP_ACC)\n"
      "  textmsg(\"rgc_control: ended\")\n"
      "end\n";
  return s;
}

}  // namespace rgc
