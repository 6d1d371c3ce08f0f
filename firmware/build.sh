#!/usr/bin/env bash
# Build the rig firmware for the Arduino Mega 2560 (ATmega2560, 16 MHz) with Debian's AVR
# toolchain and Arduino core; write firmware/build/softtwin_rig.{elf,hex} (and for simavr the
# timing image softtwin_timing.elf and softtwin_rig_sensors.elf, the sketch with six pressure
# sensors, for twin emulate --firmware), print flash and RAM use, and fail when either exceeds 75 %
# of the chip (256 KiB flash, 8 KiB SRAM). Our sources compile with -Wall -Wextra -Werror; the
# Arduino core is compiled with its warnings off (-w), as the Arduino IDE does.
# Missing packages are installed with apt-get (non-interactive; sudo when not root).
# Usage: firmware/build.sh [--no-install]
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
SRC="$HERE/softtwin_rig"
OUT="$HERE/build"
CORE=/usr/share/arduino/hardware/arduino/avr/cores/arduino
VARIANT=/usr/share/arduino/hardware/arduino/avr/variants/mega
PKGS=(gcc-avr binutils-avr avr-libc arduino-core-avr simavr libsimavr-dev libsimavrparts1)
FLASH_BYTES=262144
RAM_BYTES=8192
LIMIT_PCT=75

have_tools() {
  command -v avr-gcc >/dev/null && command -v avr-g++ >/dev/null && command -v avr-size \
    >/dev/null && [ -f "$CORE/Arduino.h" ] && [ -f /usr/lib/avr/include/avr/io.h ] \
    && command -v simavr >/dev/null && [ -f /usr/include/simavr/sim_avr.h ]
}

if ! have_tools; then
  if [ "${1:-}" = "--no-install" ]; then
    echo "build.sh: AVR toolchain missing; allowed: install ${PKGS[*]}" >&2
    exit 2
  fi
  SUDO=""
  [ "$(id -u)" = 0 ] || SUDO="sudo"
  echo "build.sh: installing ${PKGS[*]} with apt-get" >&2
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get install -y --no-install-recommends "${PKGS[@]}" >/dev/null 2>&1 || {
    $SUDO apt-get update -qq >/dev/null
    $SUDO apt-get install -y --no-install-recommends "${PKGS[@]}" >/dev/null
  }
fi

MCU=(-mmcu=atmega2560 -DF_CPU=16000000L -DARDUINO=10807 -DARDUINO_AVR_MEGA2560 -DARDUINO_ARCH_AVR)
INC=(-I"$CORE" -I"$VARIANT" -I"$SRC")
COMMON=(-Os -g -ffunction-sections -fdata-sections)
CFLAGS=("${COMMON[@]}" -std=gnu11)
CXXFLAGS=("${COMMON[@]}" -std=gnu++11 -fno-exceptions -fno-threadsafe-statics)
STRICT=(-Wall -Wextra -Werror)
# Debian's avr-gcc 5.4 <float.h> lacks DECIMAL_DIG in C++ that the core's WString.cpp uses
# (9 = decimal digits that round-trip a 24-bit-mantissa float; AVR double is the same type).
CORE_FIX=(-DDECIMAL_DIG=9)

rm -rf "$OUT"
mkdir -p "$OUT/core" "$OUT/obj"

# The Arduino core: warnings off (-w), not our code.
for f in "$CORE"/*.c "$CORE"/*.cpp "$CORE"/*.S; do
  [ -e "$f" ] || continue
  o="$OUT/core/$(basename "$f").o"
  case "$f" in
    *.c) avr-gcc "${MCU[@]}" "${CFLAGS[@]}" -w "${INC[@]}" -c "$f" -o "$o" ;;
    *.cpp) avr-g++ "${MCU[@]}" "${CXXFLAGS[@]}" -w "${CORE_FIX[@]}" "${INC[@]}" -c "$f" -o "$o" ;;
    *.S) avr-gcc "${MCU[@]}" -x assembler-with-cpp "${INC[@]}" -c "$f" -o "$o" ;;
  esac
done
avr-gcc-ar rcs "$OUT/core.a" "$OUT"/core/*.o 2>/dev/null || avr-ar rcs "$OUT/core.a" "$OUT"/core/*.o

# Our sources: -Wall -Wextra -Werror.
OBJS=()
for f in "$SRC"/*.c "$SRC"/*.cpp; do
  o="$OUT/obj/$(basename "$f").o"
  case "$f" in
    *.c) avr-gcc "${MCU[@]}" "${CFLAGS[@]}" "${STRICT[@]}" "${INC[@]}" -c "$f" -o "$o" ;;
    *.cpp) avr-g++ "${MCU[@]}" "${CXXFLAGS[@]}" "${STRICT[@]}" "${INC[@]}" -c "$f" -o "$o" ;;
  esac
  OBJS+=("$o")
done
{ echo '#include <Arduino.h>'; echo "#line 1 \"softtwin_rig.ino\""; cat "$SRC/softtwin_rig.ino"; } \
  >"$OUT/obj/softtwin_rig.ino.cpp"
avr-g++ "${MCU[@]}" "${CXXFLAGS[@]}" "${STRICT[@]}" "${INC[@]}" -c "$OUT/obj/softtwin_rig.ino.cpp" \
  -o "$OUT/obj/softtwin_rig.ino.o"
# The same sketch with pressure sensors on all six chambers: the image `twin emulate --firmware`
# runs by default (the virtual rig's ADC inputs carry the twin's chamber pressures).
avr-g++ "${MCU[@]}" "${CXXFLAGS[@]}" "${STRICT[@]}" "${INC[@]}" -DSOFTTWIN_PRESSURE_FITTED=0x3F \
  -c "$OUT/obj/softtwin_rig.ino.cpp" -o "$OUT/obj/softtwin_rig_sensors.ino.o"
avr-g++ "${MCU[@]}" "${CXXFLAGS[@]}" "${STRICT[@]}" "${INC[@]}" -c "$HERE/timing/timing_main.cpp" \
  -o "$OUT/obj/timing_main.o"

LDFLAGS=(-Os -Wl,--gc-sections)
avr-gcc "${MCU[@]}" "${LDFLAGS[@]}" -o "$OUT/softtwin_rig.elf" "$OUT/obj/softtwin_rig.ino.o" \
  "${OBJS[@]}" "$OUT/core.a" -lm
avr-gcc "${MCU[@]}" "${LDFLAGS[@]}" -o "$OUT/softtwin_rig_sensors.elf" \
  "$OUT/obj/softtwin_rig_sensors.ino.o" "${OBJS[@]}" "$OUT/core.a" -lm
avr-gcc "${MCU[@]}" "${LDFLAGS[@]}" -o "$OUT/softtwin_timing.elf" "$OUT/obj/timing_main.o" \
  "${OBJS[@]}" "$OUT/core.a" -lm
avr-objcopy -O ihex -R .eeprom "$OUT/softtwin_rig.elf" "$OUT/softtwin_rig.hex"

# Flash = .text + .data (initialisers live in flash); RAM = .data + .bss (static, no heap).
read -r text data bss _ < <(avr-size -B "$OUT/softtwin_rig.elf" | tail -1)
flash=$((text + data))
ram=$((data + bss))
flash_pct=$(awk -v a="$flash" -v b="$FLASH_BYTES" 'BEGIN { printf "%.1f", 100 * a / b }')
ram_pct=$(awk -v a="$ram" -v b="$RAM_BYTES" 'BEGIN { printf "%.1f", 100 * a / b }')
echo "softtwin_rig.elf: flash $flash B of $FLASH_BYTES ($flash_pct %), RAM $ram B of $RAM_BYTES" \
  "($ram_pct %) static"
echo "wrote $OUT/softtwin_rig.elf, $OUT/softtwin_rig.hex, $OUT/softtwin_rig_sensors.elf," \
  "$OUT/softtwin_timing.elf"
status=0
if [ $((flash * 100)) -gt $((FLASH_BYTES * LIMIT_PCT)) ]; then
  echo "build.sh: flash use = $flash B ($flash_pct %); allowed: <= $LIMIT_PCT %" >&2
  status=1
fi
if [ $((ram * 100)) -gt $((RAM_BYTES * LIMIT_PCT)) ]; then
  echo "build.sh: RAM use = $ram B ($ram_pct %); allowed: <= $LIMIT_PCT %" >&2
  status=1
fi
exit $status
