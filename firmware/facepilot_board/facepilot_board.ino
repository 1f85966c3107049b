// facepilot board sketch: an ATmega32U4 (Arduino Leonardo / Micro) differential-drive robot
// driven by `facepilot robot --serial PORT` over USB serial at 115200 baud.
//
// Line protocol (see firmware/README.md):
//   host → board  "<seq> <CMD>\n"   CMD: FWD BWD IS LT RT ARM DIS PCK DRP RC STOP, or "PING\n"
//   board → host  "ACK <seq> OK <armed> <stopped> <speed 1-3> <holding> <camera_deg>\n"
//                 "ACK <seq> ERR <reason>\n", "PONG\n", "HELLO facepilot-board 1\n" at boot
// Safety: the board halts the motors by itself if no line arrives for 1000 ms (the bridge's
// own watchdog sends STOP after 500 ms of silence on the network link).

#include <Servo.h>
#include "board_logic.h"  // the command state machine, shared with the host's emulator

// Pins: an L298N-style dual H-bridge (PWM + direction per side), two hobby servos.
const uint8_t LEFT_PWM = 5, LEFT_DIR = 4, RIGHT_PWM = 6, RIGHT_DIR = 7;
const uint8_t GRIPPER_PIN = 9, CAMERA_PIN = 10;
const uint8_t SPEED_PWM[3] = {90, 160, 255};

Servo gripper, camera;
BoardLogic board;
char line[32];
char reply[64];
uint8_t len = 0;
bool overlong = false;  // the line in progress is too long: dropped up to its newline

void drive(int left, int right) {
  digitalWrite(LEFT_DIR, left >= 0 ? HIGH : LOW);
  digitalWrite(RIGHT_DIR, right >= 0 ? HIGH : LOW);
  analogWrite(LEFT_PWM, constrain(abs(left), 0, 255));
  analogWrite(RIGHT_PWM, constrain(abs(right), 0, 255));
}

// Motors and servos follow the state machine.
void apply() {
  gripper.write(board.holding ? 20 : 90);
  camera.write(board.camera_deg);
  if (!board.armed) { drive(0, 0); return; }
  int v = board.motion * SPEED_PWM[board.speed_level - 1];
  if (millis() < board.turn_until) {
    int t = SPEED_PWM[0] * board.turn_dir;
    drive(v - t, v + t);
  } else {
    drive(v, v);
  }
}

void setup() {
  pinMode(LEFT_PWM, OUTPUT); pinMode(LEFT_DIR, OUTPUT);
  pinMode(RIGHT_PWM, OUTPUT); pinMode(RIGHT_DIR, OUTPUT);
  drive(0, 0);
  gripper.attach(GRIPPER_PIN);
  camera.attach(CAMERA_PIN);
  board_init(&board, millis());
  apply();
  Serial.begin(115200);
  while (!Serial) {}
  Serial.println("HELLO facepilot-board 1");
}

void loop() {
  while (Serial.available()) {
    char c = Serial.read();
    if (c == '\r') continue;
    if (c == '\n') {
      line[len] = 0;
      if (!overlong && len > 0 && board_handle(&board, line, millis(), reply, sizeof reply) > 0) Serial.println(reply);
      len = 0;
      overlong = false;
    } else if (overlong) {
      // skip the rest of an over-long line
    } else if (len < sizeof(line) - 1) {
      line[len++] = c;
    } else {
      overlong = true;  // 32 bytes or more: drop the whole line
      len = 0;
    }
  }
  board_tick(&board, millis());
  apply();
}
