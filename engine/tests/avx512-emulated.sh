#!/usr/bin/env bash
# Runs the engine's lane tests (the eight-lane AVX-512 kernels against the one-lane code, bit
# for bit) on an emulated CPU that has AVX-512, for machines that do not: Bochs (Debian's
# build has EVEX) as an Intel Skylake-X, booting Debian's kernel from a CD image whose
# initramfs holds the engine's unit-test binary, statically linked, as the only program.
#
#   engine/tests/avx512-emulated.sh [FILTER...]      # default filter: lane
#
# Needs (Debian): bochs bochs-term bochsbios vgabios isolinux syslinux-common xorriso cpio gcc, and the
# package registry for one kernel image (`apt-get download`, kept in $MUDCRACK_EMU_DIR).
# About 2 minutes to build the tests and 4-6 minutes of emulation (some 40 million
# instructions a second; Linux boots in about 7 billion). Exit status 0 only when every test
# passed on an emulated CPU that reported AVX-512 F; the tests themselves refuse to pass by
# comparing nothing (MUDCRACK_REQUIRE_LANES=8).
set -euo pipefail

repo=$(cd "$(dirname "$0")/../.." && pwd)
work=${MUDCRACK_EMU_DIR:-$repo/target/emulated}
filters=("$@")
[ ${#filters[@]} -gt 0 ] || filters=(lane)
mkdir -p "$work"
cd "$work"

for tool in bochs xorriso cpio gcc; do
  command -v "$tool" >/dev/null || { echo "avx512-emulated: $tool is not installed" >&2; exit 2; }
done
isolinux=/usr/lib/ISOLINUX/isolinux.bin
ldlinux=/usr/lib/syslinux/modules/bios/ldlinux.c32
for f in "$isolinux" "$ldlinux" /usr/share/bochs/BIOS-bochs-latest /usr/share/bochs/VGABIOS-lgpl-latest; do
  [ -e "$f" ] || { echo "avx512-emulated: $f is missing" >&2; exit 2; }
done

# The kernel: Debian's current one, downloaded once.
if ! ls kernel/boot/vmlinuz-* >/dev/null 2>&1; then
  pkg=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')
  [ -n "$pkg" ] || { echo "avx512-emulated: no linux-image package found" >&2; exit 2; }
  apt-get download "$pkg" >/dev/null 2>&1 || { echo "avx512-emulated: cannot download $pkg" >&2; exit 2; }
  dpkg-deb -x "$pkg"_*.deb kernel
  rm -f "$pkg"_*.deb
fi
vmlinuz=$(ls kernel/boot/vmlinuz-* | head -1)

# The engine's unit tests, static (the initramfs has no C library), in a target directory
# of their own so that the flags do not rebuild the workspace's.
echo "avx512-emulated: building the engine's unit tests (static)" >&2
test_bin=$(cd "$repo" && RUSTFLAGS="-C target-feature=+crt-static" CARGO_TARGET_DIR="$work/target" \
  cargo test --release -p mudcrack-engine --lib --no-run --target x86_64-unknown-linux-gnu \
  --message-format=json 2>/dev/null |
  python3 -c 'import json,sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["kind"] == ["lib"]:
        print(m["executable"])')
[ -x "$test_bin" ] || { echo "avx512-emulated: the test build failed" >&2; exit 1; }

# PID 1 of the emulated machine: runs /test with the arguments in /args, prints its exit
# status, powers off.
rm -rf root iso && mkdir -p root/proc root/dev root/tmp iso/isolinux
cat > init.c <<'C'
#include <cpuid.h>
#include <stdio.h>
#include <string.h>
#include <sys/mount.h>
#include <sys/reboot.h>
#include <sys/wait.h>
#include <unistd.h>
int main(void) {
  unsigned a, b, c, d;
  __cpuid_count(7, 0, a, b, c, d);
  printf("EMULATED-AVX512F: %u\n", (b >> 16) & 1);
  mount("proc", "/proc", "proc", 0, 0);
  mount("devtmpfs", "/dev", "devtmpfs", 0, 0);
  char buf[4096], *argv[64];
  int n = 0;
  argv[n++] = "/test";
  FILE *f = fopen("/args", "r");
  size_t len = f ? fread(buf, 1, sizeof buf - 1, f) : 0;
  buf[len] = 0;
  for (char *t = strtok(buf, "\n"); t && n < 63; t = strtok(0, "\n")) argv[n++] = t;
  argv[n] = 0;
  fflush(stdout);
  pid_t p = fork();
  if (p == 0) {
    char *env[] = {"RUST_BACKTRACE=1", "HOME=/", "MUDCRACK_REQUIRE_LANES=8", 0};
    execve("/test", argv, env);
    perror("execve");
    _exit(127);
  }
  int st = 0;
  waitpid(p, &st, 0);
  printf("EMULATED-EXIT: %d\n", WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st));
  /* The emulator buffers its serial file: padding pushes the last lines out before it quits. */
  for (int i = 0; i < 64; i++) printf("%064d\n", 0);
  fflush(stdout);
  sleep(1);
  sync();
  reboot(RB_POWER_OFF);
  return 0;
}
C
gcc -O2 -static -o root/init init.c
strip -o root/test "$test_bin"
printf -- '--include-ignored\n--test-threads\n1\n' > root/args
printf -- '%s\n' "${filters[@]}" >> root/args
(cd root && find . | cpio -o -H newc 2>/dev/null | gzip -1) > iso/initrd.gz
cp "$vmlinuz" iso/vmlinuz
cp "$isolinux" "$ldlinux" iso/isolinux/
# clearcpuid=xsaves,xsavec: Bochs 2.7 reports the standard XSAVE area's size for the
# compacted forms too (CPUID 0xD.1), so Linux, finding the sizes inconsistent, turns XSAVE
# off, and with it AVX and AVX-512; on plain XSAVE(OPT) they agree.
cat > iso/isolinux/isolinux.cfg <<'CFG'
DEFAULT linux
LABEL linux
  KERNEL /vmlinuz
  APPEND initrd=/initrd.gz console=ttyS0 quiet panic=-1 clearcpuid=xsaves,xsavec mitigations=off nokaslr lpj=2000000
CFG
xorriso -as mkisofs -quiet -o boot.iso -b isolinux/isolinux.bin -c isolinux/boot.cat \
  -no-emul-boot -boot-load-size 4 -boot-info-table iso/ 2>/dev/null

cat > bochsrc <<'RC'
megs: 512
cpu: model=corei7_skylake_x, count=1, ips=300000000
romimage: file=/usr/share/bochs/BIOS-bochs-latest
vgaromimage: file=/usr/share/bochs/VGABIOS-lgpl-latest
ata0-master: type=cdrom, path=boot.iso, status=inserted
boot: cdrom
com1: enabled=1, mode=file, dev=serial.out
display_library: term
log: bochs.log
clock: sync=none
RC
# Debian's Bochs stops in its debugger at start: `c` continues. Its text display wants a
# terminal, which `script` gives it.
echo c > debugger.rc
rm -f serial.out
echo "avx512-emulated: booting the emulated Skylake-X (several minutes)" >&2
TERM=xterm timeout 1800 script -qfc "bochs -q -f bochsrc -rc debugger.rc" /dev/null >bochs.stdout 2>&1 || true

tr -d '\r' < serial.out | grep -v '^0\{64\}$' | sed -n '/^EMULATED-AVX512F/,$p' || true
grep -q '^EMULATED-AVX512F: 1' serial.out || { echo "avx512-emulated: the emulated CPU reported no AVX-512 F" >&2; exit 1; }
grep -q '^EMULATED-EXIT: 0' serial.out || { echo "avx512-emulated: the tests failed (or did not finish): $work/serial.out" >&2; exit 1; }
echo "avx512-emulated: passed" >&2
