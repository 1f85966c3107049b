# Sourced by the realface_*.sh scripts: their shared options and set-up. Leaves model,
# calibrate, shared, bin (the facepilot binary, built if missing) and dir (--keep DIR, or a
# temporary folder removed on exit) set, the working directory the repository's root.
# --help prints the calling script's header (its lines 2 to $help_lines). A script that reads
# nothing from ../shared/realface sets needs_shared=0 first.
name=$(basename "$0")
self="$(cd "$(dirname "$0")" && pwd)/$name"
cd "$(dirname "$self")/.."
model=models/default calibrate=0 shared="${FACEPILOT_SHARED:-../shared}" keep=""
while [ $# -gt 0 ]; do
    case "$1" in
        --model) model="$2"; shift 2 ;;
        --calibrate) calibrate="$2"; shift 2 ;;
        --shared) shared="$2"; shift 2 ;;
        --keep) keep="$2"; shift 2 ;;
        -h|--help) sed -n "2,${help_lines}p" "$self"; exit 0 ;;
        *) echo "$name: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
command -v ffmpeg >/dev/null || { echo "$name: needs ffmpeg (scripts/setup.sh installs it)" >&2; exit 1; }
[ "${needs_shared:-1}" = 0 ] || [ -d "$shared/realface" ] || { echo "$name: no $shared/realface (give --shared DIR)" >&2; exit 1; }
bin="${FACEPILOT_BIN:-${CARGO_TARGET_DIR:-target}/release/facepilot}"
[ -x "$bin" ] || cargo build --release --quiet
if [ -n "$keep" ]; then dir="$keep"; mkdir -p "$dir"; else dir=$(mktemp -d); trap 'rm -rf "$dir"' EXIT; fi
