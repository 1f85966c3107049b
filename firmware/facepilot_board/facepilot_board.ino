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

// Pins: an L298N-style dual H-bridge (PWM + direction per side), two hobby servos.
const uint8_t LEFT_PWM = 5, LEFT_DIR = 4, RIGHT_PWM = 6, RIGHT_DIR = 7;
const uint8_t GRIPPER_PIN = 9, CAMERA_PIN = 10;
const uint8_t SPEED_PWM[3] = {90, 160, 255};
const unsigned long TURN_MS = 250;       // a 30° turn on the reference chassis; calibrate
const unsigned long SILENCE_MS = 1000;   // board-side watchdog

Servo gripper, camera;
bool armed = false, stopped = false, holding = false;
uint8_t speedLevel = 1;
int cameraDeg = 0;
int motion = 0;                 // -1 backward, 0 idle, +1 forward
unsigned long turnUntil = 0;    // millis() until which a turn runs
int turnDir = 0;                // +1 left, -1 right
unsigned long lastLine = 0;
char line[32];
uint8_t len = 0;

void drive(int left, int right) {
  digitalWrite(LEFT_DIR, left >= 0 ? HIGH : LOW);
  digitalWrite(RIGHT_DIR, right >= 0 ? HIGH : LOW);
  analogWrite(LEFT_PWM, constrain(abs(left), 0, 255));
  analogWrite(RIGHT_PWM, constrain(abs(right), 0, 255));
}

void updateMotors() {
  if (!armed) { drive(0, 0); return; }
  int v = motion * SPEED_PWM[speedLevel - 1];
  if (millis() < turnUntil) {
    int t = SPEED_PWM[0] * turnDir;
    drive(v - t, v + t);
  } else {
    drive(v, v);
  }
}

void ack(const char *seq) {
  Serial.print("ACK "); Serial.print(seq); Serial.print(" OK ");
  Serial.print(armed ? 1 : 0); Serial.print(' ');
  Serial.print(stopped ? 1 : 0); Serial.print(' ');
  Serial.print(speedLevel); Serial.print(' ');
  Serial.print(holding ? 1 : 0); Serial.print(' ');
  Serial.println(cameraDeg);
}

void refuse(const char *seq, const char *why) {
  Serial.print("ACK "); Serial.print(seq); Serial.print(" ERR "); Serial.println(why);
}

void handle(char *text) {
  if (strcmp(text, "PING") == 0) { Serial.println("PONG"); return; }
  char *seq = strtok(text, " ");
  char *cmd = strtok(NULL, " ");
  if (!seq || !cmd) return;
  bool needsArm = !(strcmp(cmd, "ARM") == 0 || strcmp(cmd, "DIS") == 0 ||
                    strcmp(cmd, "STOP") == 0 || strcmp(cmd, "RC") == 0);
  if (needsArm && !armed) {
    refuse(seq, stopped ? "stopped (DIS latched): send ARM" : "disarmed: send ARM");
    return;
  }
  if (strcmp(cmd, "FWD") == 0) motion = 1;
  else if (strcmp(cmd, "BWD") == 0) motion = -1;
  else if (strcmp(cmd, "STOP") == 0) { motion = 0; turnUntil = 0; }
  else if (strcmp(cmd, "IS") == 0) speedLevel = speedLevel % 3 + 1;
  else if (strcmp(cmd, "LT") == 0) { turnDir = 1; turnUntil = millis() + TURN_MS; }
  else if (strcmp(cmd, "RT") == 0) { turnDir = -1; turnUntil = millis() + TURN_MS; }
  else if (strcmp(cmd, "ARM") == 0) { armed = true; stopped = false; }
  else if (strcmp(cmd, "DIS") == 0) { armed = false; stopped = true; motion = 0; turnUntil = 0; }
  else if (strcmp(cmd, "PCK") == 0) { gripper.write(20); holding = true; }
  else if (strcmp(cmd, "DRP") == 0) {
    if (!holding) { refuse(seq, "not holding anything"); return; }
    gripper.write(90); holding = false;
  }
  else if (strcmp(cmd, "RC") == 0) { cameraDeg = (cameraDeg + 45) % 180; camera.write(cameraDeg); }
  else { refuse(seq, "unknown command"); return; }
  updateMotors();
  ack(seq);
}

void setup() {
  pinMode(LEFT_PWM, OUTPUT); pinMode(LEFT_DIR, OUTPUT);
  pinMode(RIGHT_PWM, OUTPUT); pinMode(RIGHT_DIR, OUTPUT);
  drive(0, 0);
  gripper.attach(GRIPPER_PIN); gripper.write(90);
  camera.attach(CAMERA_PIN); camera.write(0);
  Serial.begin(115200);
  while (!Serial) {}
  Serial.println("HELLO facepilot-board 1");
  lastLine = millis();
}

void loop() {
  while (Serial.available()) {
    char c = Serial.read();
    if (c == '\r') continue;
    if (c == '\n') {
      line[len] = 0;
      if (len > 0) handle(line);
      len = 0;
      lastLine = millis();
    } else if (len < sizeof(line) - 1) {
      line[len++] = c;
    } else {
      len = 0;  // over-long line: drop it
    }
  }
  if (millis() - lastLine > SILENCE_MS && motion != 0) { motion = 0; turnUntil = 0; }
  updateMotors();
}
