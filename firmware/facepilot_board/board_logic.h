// The board's command state machine, in plain C: the sketch (facepilot_board.ino) runs it on
// the microcontroller, and facepilot-robot compiles the same file on the host (cc) as the
// board emulator its tests talk to, so the two can never disagree.
#ifndef FACEPILOT_BOARD_LOGIC_H
#define FACEPILOT_BOARD_LOGIC_H

#include <stdbool.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define BOARD_TURN_MS 250UL     // a 30° turn on the reference chassis; calibrate
#define BOARD_SILENCE_MS 1000UL // board-side watchdog: no line this long → motors stop
#define BOARD_CAMERA_STEP 45    // degrees per RC
#define BOARD_CAMERA_RANGE 180  // a hobby servo's travel: RC wraps here

typedef struct {
  bool armed, stopped, holding;
  uint8_t speed_level;          // 1-3
  int camera_deg;               // 0 .. BOARD_CAMERA_RANGE - BOARD_CAMERA_STEP
  int motion;                   // -1 backward, 0 idle, +1 forward
  unsigned long turn_until;     // ms until which a turn runs
  int turn_dir;                 // +1 left, -1 right
  unsigned long last_line;      // ms of the last line received
} BoardLogic;

// The state at boot.
void board_init(BoardLogic *b, unsigned long now_ms);

// Handles one received line (no newline; modified in place) at `now_ms`, and writes the reply
// line (no newline) into `reply` (`size` bytes with its terminating NUL). Returns the reply's
// length; 0 for a line that gets no reply.
int board_handle(BoardLogic *b, char *line, unsigned long now_ms, char *reply, int size);

// Called every loop: stops the motion after BOARD_SILENCE_MS without a line, and ends turns.
void board_tick(BoardLogic *b, unsigned long now_ms);

#ifdef __cplusplus
}
#endif

#endif
