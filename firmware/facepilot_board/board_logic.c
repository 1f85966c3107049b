// The board's command state machine; see board_logic.h.
#include "board_logic.h"

#include <stdio.h>
#include <string.h>

void board_init(BoardLogic *b, unsigned long now_ms) {
  memset(b, 0, sizeof *b);
  b->speed_level = 1;
  b->last_line = now_ms;
}

static int ack(const BoardLogic *b, const char *seq, char *reply, int size) {
  return snprintf(reply, (size_t)size, "ACK %s OK %d %d %d %d %d", seq, b->armed ? 1 : 0, b->stopped ? 1 : 0,
                  (int)b->speed_level, b->holding ? 1 : 0, b->camera_deg);
}

static int refuse(const char *seq, const char *why, char *reply, int size) {
  return snprintf(reply, (size_t)size, "ACK %s ERR %s", seq, why);
}

int board_handle(BoardLogic *b, char *line, unsigned long now_ms, char *reply, int size) {
  b->last_line = now_ms;
  if (strcmp(line, "PING") == 0) return snprintf(reply, (size_t)size, "PONG");
  char *seq = strtok(line, " ");
  char *cmd = strtok(NULL, " ");
  if (!seq || !cmd) return 0;
  bool needs_arm = !(strcmp(cmd, "ARM") == 0 || strcmp(cmd, "DIS") == 0 || strcmp(cmd, "STOP") == 0 ||
                     strcmp(cmd, "RC") == 0);
  if (needs_arm && !b->armed) {
    return refuse(seq, b->stopped ? "stopped (DIS latched): send ARM" : "disarmed: send ARM", reply, size);
  }
  if (strcmp(cmd, "FWD") == 0) b->motion = 1;
  else if (strcmp(cmd, "BWD") == 0) b->motion = -1;
  else if (strcmp(cmd, "STOP") == 0) { b->motion = 0; b->turn_until = 0; }
  else if (strcmp(cmd, "IS") == 0) b->speed_level = (uint8_t)(b->speed_level % 3 + 1);
  else if (strcmp(cmd, "LT") == 0) { b->turn_dir = 1; b->turn_until = now_ms + BOARD_TURN_MS; }
  else if (strcmp(cmd, "RT") == 0) { b->turn_dir = -1; b->turn_until = now_ms + BOARD_TURN_MS; }
  else if (strcmp(cmd, "ARM") == 0) { b->armed = true; b->stopped = false; }
  else if (strcmp(cmd, "DIS") == 0) { b->armed = false; b->stopped = true; b->motion = 0; b->turn_until = 0; }
  else if (strcmp(cmd, "PCK") == 0) b->holding = true;
  else if (strcmp(cmd, "DRP") == 0) {
    if (!b->holding) return refuse(seq, "not holding anything", reply, size);
    b->holding = false;
  }
  else if (strcmp(cmd, "RC") == 0) b->camera_deg = (b->camera_deg + BOARD_CAMERA_STEP) % BOARD_CAMERA_RANGE;
  else return refuse(seq, "unknown command", reply, size);
  return ack(b, seq, reply, size);
}

void board_tick(BoardLogic *b, unsigned long now_ms) {
  if (now_ms - b->last_line > BOARD_SILENCE_MS && b->motion != 0) {
    b->motion = 0;
    b->turn_until = 0;
  }
}
