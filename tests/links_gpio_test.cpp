// GPIO lines and devices on the simulated chip: edges as loop events, the e-stop putting
// M112 on the wire ahead of the queue, the runout pausing a stream, the reset pulse, and
// the devices a machine profile's `gpio:` section names.
#include <gtest/gtest.h>

#include <boost/asio/io_context.hpp>
#include <string>
#include <system_error>
#include <vector>

#include "drivers/gpio_devices.hpp"
#include "hal/gpiod_chip.hpp"
#include "hal/sim_gpio.hpp"
#include "host/simulated_rig.hpp"
#include "shipped_profile.hpp"

namespace trunnion::test {
namespace {

using host::SimulatedRig;

std::vector<std::string> long_moves(int count) {
  std::vector<std::string> commands = {"G28", "G90"};
  for (int i = 0; i < count; ++i) commands.push_back(i % 2 ? "G1 X50 F3000" : "G1 X-50 F3000");
  return commands;
}

TEST(LinksGpio, SimulatedInputReportsEdgesOnTheLoopAfterActiveLow) {
  boost::asio::io_context io;
  hal::SimulatedGpioChip chip(io, "gpiochip0", 8);
  chip.set_level(3, true);  // pulled up: an active-low switch at rest
  io.run();
  io.restart();
  std::unique_ptr<hal::GpioInput> input = chip.request_input({3, true, "test"});
  EXPECT_FALSE(input->value());
  std::vector<bool> edges;
  input->on_edge([&](const hal::GpioEdge& edge) { edges.push_back(edge.active); });
  chip.set_level(3, false);
  EXPECT_TRUE(edges.empty()) << "a handler ran inside set_level";
  chip.set_level(3, false);  // no change, no edge
  chip.set_level(3, true);
  io.run();
  EXPECT_EQ(edges, (std::vector<bool>{true, false}));
  EXPECT_EQ(input->name(), "gpiochip0 line 3");
}

TEST(LinksGpio, SimulatedChipRefusesBusyAndMissingLines) {
  boost::asio::io_context io;
  hal::SimulatedGpioChip chip(io, "gpiochip1", 4);
  std::unique_ptr<hal::GpioOutput> out = chip.request_output({2, false, "test"}, true);
  EXPECT_TRUE(chip.level(2));
  try {
    chip.request_input({2, false, "test"});
    FAIL() << "a held line was requested twice";
  } catch (const std::system_error& e) {
    EXPECT_EQ(e.code().value(), EBUSY);
    EXPECT_NE(std::string(e.what()).find("gpiochip1 line 2"), std::string::npos) << e.what();
  }
  EXPECT_THROW(chip.request_input({4, false, "test"}), std::system_error);
  out.reset();
  EXPECT_FALSE(chip.requested(2));
  EXPECT_NO_THROW(chip.request_input({2, false, "test"}));
}

// The e-stop's edge puts M112 on the wire as the next write, ahead of the lines the
// streamer still holds, and nothing follows it.
TEST(LinksGpio, EmergencyStopEdgeSendsM112AheadOfTheQueuedLines) {
  SimulatedRig rig({}, long_moves(200));
  hal::SimulatedGpioChip chip(rig.io, "gpiochip0");
  chip.set_level(17, true);  // active low, released
  rig.io.poll();
  std::string reason;
  drivers::EmergencyStopInput estop(chip.request_input({17, true, "estop"}),
                                    [&](const std::string& why) {
                                      reason = why;
                                      rig.session.emergency_stop(why);
                                    });
  struct Write {
    hal::Seconds time;
    std::string bytes;
  };
  std::vector<Write> writes;
  rig.session.trace([&](char direction, hal::Seconds t, std::string_view text) {
    if (direction == '>') writes.push_back({t, std::string(text)});
  });
  rig.clock.call_at(2.0, [&] { chip.set_level(17, false); });
  ASSERT_TRUE(rig.run(100.0));

  EXPECT_TRUE(estop.triggered());
  EXPECT_EQ(reason, "emergency stop input gpiochip0 line 17 active");
  EXPECT_EQ(rig.streamer.state(), drivers::StreamState::stopped);
  EXPECT_NE(rig.streamer.failure().find(reason), std::string::npos) << rig.streamer.failure();
  EXPECT_LT(rig.streamer.confirmed_lines(), rig.streamer.total_lines());  // lines were queued
  ASSERT_FALSE(writes.empty());
  EXPECT_EQ(writes.back().bytes, "\nM112\n");
  // Every write after the edge is the M112: at most the write already on the wire at 2.0 s
  // went before it.
  for (std::size_t i = 0; i + 1 < writes.size(); ++i) EXPECT_LE(writes[i].time, 2.0);
  EXPECT_TRUE(rig.board.statistics().killed);
  EXPECT_EQ(rig.board.log().back().command, "M112");
  EXPECT_FALSE(estop.rearm());  // still pressed
  chip.set_level(17, true);
  rig.io.restart();
  rig.io.poll();
  EXPECT_TRUE(estop.rearm());
  EXPECT_FALSE(estop.triggered());
}

TEST(LinksGpio, EmergencyStopAlreadyPressedWhenRequestedTriggers) {
  boost::asio::io_context io;
  hal::SimulatedGpioChip chip(io, "gpiochip0");
  chip.set_level(5, true);  // active high, pressed
  io.run();
  io.restart();
  int stops = 0;
  drivers::EmergencyStopInput estop(chip.request_input({5, false, "estop"}),
                                    [&](const std::string&) { ++stops; });
  EXPECT_EQ(stops, 0) << "the callback ran inside the constructor";
  io.run();
  EXPECT_EQ(stops, 1);
  // Latched: more edges while latched call nothing.
  chip.set_level(5, false);
  chip.set_level(5, true);
  io.restart();
  io.run();
  EXPECT_EQ(stops, 1);
}

// A runout pauses the stream: the board runs what was sent, nothing new goes out; once the
// filament is back and the host unpauses, the job completes with every line once.
TEST(LinksGpio, FilamentRunoutPausesTheStreamUntilUnpaused) {
  SimulatedRig rig({}, long_moves(120));
  hal::SimulatedGpioChip chip(rig.io, "gpiochip0");
  std::vector<std::string> runouts;
  drivers::FilamentRunoutInput runout(chip.request_input({23, false, "runout"}), rig.clock,
                                      [&](const std::string& why) {
                                        runouts.push_back(why);
                                        rig.session.pause();
                                      });
  // A bounce shorter than the debounce time is not a runout.
  rig.clock.call_at(1.0, [&] { chip.set_level(23, true); });
  rig.clock.call_at(1.02, [&] { chip.set_level(23, false); });
  rig.clock.call_at(3.0, [&] { chip.set_level(23, true); });
  std::size_t executed_at_pause = 0;
  std::size_t executed_later = 0;
  rig.clock.call_at(60.0, [&] { executed_at_pause = rig.board.log().size(); });
  rig.clock.call_at(90.0, [&] {
    executed_later = rig.board.log().size();
    chip.set_level(23, false);
    rig.session.unpause();
  });
  ASSERT_TRUE(rig.run(2000.0));
  ASSERT_EQ(runouts.size(), 1u);
  EXPECT_EQ(runouts[0], "filament runout on gpiochip0 line 23");
  EXPECT_EQ(runout.runouts(), 1u);
  EXPECT_FALSE(runout.runout());
  EXPECT_GT(executed_at_pause, 0u);
  EXPECT_EQ(executed_later, executed_at_pause) << "lines went out while paused";
  EXPECT_EQ(rig.streamer.state(), drivers::StreamState::done) << rig.streamer.failure();
  std::size_t next = 1;
  for (const sim::LogEntry& entry : rig.board.log()) {
    if (!entry.line_number || *entry.line_number == 0) continue;
    ASSERT_EQ(*entry.line_number, static_cast<long>(next));
    ++next;
  }
  EXPECT_EQ(next, 123u);
}

TEST(LinksGpio, BoardResetPulsesItsActiveLowLine) {
  boost::asio::io_context io;
  hal::ManualClock clock;
  hal::SimulatedGpioChip chip(io, "gpiochip0");
  drivers::BoardResetOutput reset(chip.request_output({27, true, "reset"}, false), clock, 0.1);
  EXPECT_TRUE(chip.level(27));  // released: high
  bool done = false;
  clock.advance_to(1.0);
  ASSERT_TRUE(reset.pulse([&] { done = true; }));
  EXPECT_FALSE(chip.level(27));
  EXPECT_FALSE(reset.pulse()) << "a second pulse during the first";
  clock.advance_to(1.09);
  EXPECT_FALSE(chip.level(27));
  EXPECT_FALSE(done);
  clock.advance_to(1.1);
  EXPECT_TRUE(chip.level(27));
  EXPECT_TRUE(done);
  EXPECT_FALSE(reset.pulsing());
  // Requested high, pulled low once, back high: three levels on the wire.
  const std::vector<hal::SimulatedGpioTransition>& t = chip.output_transitions();
  ASSERT_EQ(t.size(), 3u);
  EXPECT_TRUE(t[0].high);
  EXPECT_FALSE(t[1].high);
  EXPECT_TRUE(t[2].high);
}

TEST(LinksGpio, ProfileGpioSectionOpensEveryDevice) {
  const profile::MachineProfile ac = testing::shipped_profile("ac-table-trt");
  boost::asio::io_context io;
  hal::ManualClock clock;
  hal::SimulatedGpioChip chip(io, "gpiochip0");
  chip.set_level(17, true);  // the active-low e-stop released
  io.run();
  io.restart();
  drivers::GpioChips chips([&](const std::string& name) {
    if (name != "gpiochip0") {
      throw std::system_error(ENOENT, std::generic_category(), "opening GPIO chip '" + name + "'");
    }
    return std::make_unique<hal::SimulatedGpioChip>(chip);
  });
  int stops = 0;
  drivers::GpioDevices devices =
      drivers::open_gpio_devices(ac.gpio, chips, clock, {[&](const std::string&) { ++stops; }, {}});
  ASSERT_TRUE(devices.estop && devices.filament_runout && devices.board_reset && devices.psu);
  for (unsigned offset : {17u, 22u, 23u, 27u}) EXPECT_TRUE(chip.requested(offset)) << offset;
  EXPECT_FALSE(devices.psu->on());
  devices.psu->set(true);
  EXPECT_TRUE(chip.level(22));
  chip.set_level(17, false);
  io.run();
  EXPECT_EQ(stops, 1);

  // A second set of devices on the same lines: the kernel would say busy, and so does this.
  profile::Gpio again;
  again.psu = ac.gpio.psu;
  try {
    drivers::open_gpio_devices(again, chips, clock, {});
    FAIL() << "a held line was requested twice";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(),
                 "gpio.psu: gpiochip0 line 22: already requested: Device or resource busy");
  }
  profile::Gpio elsewhere;
  elsewhere.estop = profile::GpioLine{"gpiochip9", 1, false};
  EXPECT_THROW(drivers::open_gpio_devices(elsewhere, chips, clock, {}), std::runtime_error);
}

// The libgpiod backend can only be reached this far here: no /dev/gpiochip* exists.
TEST(LinksGpio, GpiodChipThatIsNotThereIsAnErrorNamingIt) {
  boost::asio::io_context io;
  try {
    hal::GpiodChip chip(io, "/dev/gpiochip-trunnion-none");
    FAIL() << "opened a chip that does not exist";
  } catch (const std::system_error& e) {
    EXPECT_EQ(e.code().value(), ENOENT) << e.what();
    EXPECT_NE(std::string(e.what()).find("opening GPIO chip '/dev/gpiochip-trunnion-none'"),
              std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace trunnion::test
