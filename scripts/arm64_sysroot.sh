#!/usr/bin/env bash
# Builds the arm64 sysroot that the aarch64 cross build links against and that qemu-aarch64 runs
# the tests in (qemu-aarch64 -L <sysroot>): oneDNN, OpenCV core/imgproc/imgcodecs, libpng,
# libjpeg-turbo and zlib (shared and static) and Google Benchmark for arm64, every shared library they need at load time, and the arm64 C/C++ runtime
# (libc, ld-linux, libstdc++, libgcc_s, libgomp), so that qemu never mixes in another libc.
#
# Nothing arm64 is installed with apt (amd64 and arm64 oneDNN cannot be installed side by side):
# the .debs are fetched with `apt-get download` and unpacked with `dpkg-deb -x`. Only what the
# loader needs is unpacked. Starting from the shared objects of the root packages below, every
# DT_NEEDED soname is resolved inside the sysroot; one that does not resolve is looked up among the
# Depends of the packages whose objects need it (Debian derives those Depends from the same
# DT_NEEDED entries), and the package that ships it is unpacked. Data packages that the Depends also
# name (gdal-data, ...) are never unpacked. The walk repeats until every soname resolves.
#
# Usage: scripts/arm64_sysroot.sh [--force]
#   DVR_SYSROOT    the sysroot                   (default: <repo>/build/sysroot-arm64)
#   DVR_DEB_CACHE  downloaded .debs, kept        (default: <repo>/build/deb-cache-arm64)
# A stamp makes a second run a no-op; with the .deb cache a rebuild downloads nothing.
set -euo pipefail

REPO_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
SYSROOT=${DVR_SYSROOT:-$REPO_ROOT/build/sysroot-arm64}
DEB_CACHE=${DVR_DEB_CACHE:-$REPO_ROOT/build/deb-cache-arm64}
TRIPLET=aarch64-linux-gnu
STAMP=$SYSROOT/.sysroot-complete

# Unpacked whole: the libraries the project links with their headers and link-time symlinks (-dev),
# and the C/C++ runtime the test binaries run on.
ROOT_PACKAGES=(
  libc6 libgcc-s1 libstdc++6 libgomp1
  libdnnl2 libdnnl-dev
  libopencv-core406 libopencv-imgproc406 libopencv-imgcodecs406
  libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev
  libbenchmark1debian libbenchmark-dev
  libpng-dev libpng16-16 libjpeg62-turbo-dev libjpeg62-turbo zlib1g-dev zlib1g
)
# Where the arm64 loader looks for libraries, in its order.
LIB_DIRS=("lib/$TRIPLET" "usr/lib/$TRIPLET" lib usr/lib)

log() { printf '[arm64-sysroot] %s\n' "$*"; }
die() { printf '[arm64-sysroot] error: %s\n' "$*" >&2; exit 1; }

for tool in apt-get apt-cache dpkg dpkg-deb readelf tar find realpath sha256sum; do
  command -v "$tool" >/dev/null || die "'$tool' not found (scripts/install_deps.sh installs it)"
done

# The stamp records the script that built the sysroot, so editing the package list rebuilds it.
STAMP_KEY=$(sha256sum "${BASH_SOURCE[0]}" | cut -d' ' -f1)
if [[ ${1:-} != --force && -f $STAMP && $(<"$STAMP") == "$STAMP_KEY" ]]; then
  log "up to date: $SYSROOT"
  exit 0
fi

as_root() {
  if [[ $(id -u) -eq 0 ]]; then "$@"; else sudo "$@"; fi
}

# The arm64 package lists, fetched only when a .deb has to be downloaded.
apt_ready=0
ensure_arm64_lists() {
  [[ $apt_ready -eq 1 ]] && return 0
  if ! dpkg --print-foreign-architectures | grep -qx arm64; then
    log "adding the arm64 architecture to dpkg (package lists only: nothing arm64 is installed)"
    as_root dpkg --add-architecture arm64
  fi
  if ! apt-cache show libc6:arm64 >/dev/null 2>&1; then
    log "apt-get update (arm64 package lists)"
    as_root apt-get update -qq || die "apt-get update failed"
  fi
  apt_ready=1
}

# Index of the .deb cache, built once per .deb and kept beside it: <deb>.list (its files) and
# <deb>.depends (the package names in its Depends and Pre-Depends).
declare -A DEB_OF=()   # package -> cached .deb
declare -A DEPS_OF=()  # package -> package names in its Depends / Pre-Depends
declare -A SHIPS=()    # shared-object file name -> "package path" lines, over every cached .deb
index_cache() {
  local deb name path item field
  for deb in "$DEB_CACHE"/*_arm64.deb; do
    [[ -f $deb ]] || continue
    name=${deb##*/}
    name=${name%%_*}
    [[ -n ${DEB_OF[$name]:-} ]] && continue
    if [[ ! -f ${deb%.deb}.list ]]; then
      dpkg-deb --fsys-tarfile "$deb" | tar -t | sed -e 's|^\./||' -e '/\/$/d' -e '/^$/d' \
        > "${deb%.deb}.list.tmp"
      mv "${deb%.deb}.list.tmp" "${deb%.deb}.list"
    fi
    if [[ ! -f ${deb%.deb}.depends ]]; then
      dpkg-deb -f "$deb" Pre-Depends Depends > "${deb%.deb}.depends.tmp"
      mv "${deb%.deb}.depends.tmp" "${deb%.deb}.depends"
    fi
    DEB_OF[$name]=$deb
    while IFS= read -r path; do
      case ${path##*/} in
        *.so | *.so.*) SHIPS[${path##*/}]+="$name $path"$'\n' ;;
      esac
    done < "${deb%.deb}.list"
    DEPS_OF[$name]=""
    while IFS= read -r field; do
      field=${field#*:}
      field=${field//|/,}
      IFS=, read -r -a items <<< "$field"
      for item in "${items[@]}"; do
        item=${item%%(*}
        item=${item// /}
        item=${item%%:*}
        [[ -n $item ]] && DEPS_OF[$name]+="$item "
      done
    done < "${deb%.deb}.depends"
  done
}

# Downloads, in one apt-get call, those of the named packages that are not cached yet. A name with
# no arm64 candidate (an architecture-independent data package, a virtual package) ships no arm64
# library and is skipped.
download() {
  local wanted=() available=() p
  for p in "$@"; do
    [[ -n ${DEB_OF[$p]:-} ]] || wanted+=("$p")
  done
  [[ ${#wanted[@]} -eq 0 ]] && return 0
  ensure_arm64_lists
  mapfile -t available < <(
    apt-cache show --no-all-versions "${wanted[@]/%/:arm64}" 2>/dev/null |
      awk '/^Package:/ { p = $2 } /^Architecture: arm64$/ { print p }' | sort -u)
  [[ ${#available[@]} -eq 0 ]] && return 0
  log "downloading ${#available[@]} package(s): ${available[*]}"
  (cd "$DEB_CACHE" &&
    apt-get -qq -o APT::Sandbox::User=root download "${available[@]/%/:arm64}" >/dev/null) ||
    die "apt-get download failed for: ${available[*]}"
  index_cache
}

declare -A UNPACKED=()  # package -> 1
declare -A OWNER=()     # sysroot-relative path -> the package that shipped it
unpack() {
  local pkg=$1 path
  [[ -n ${UNPACKED[$pkg]:-} ]] && return 0
  [[ -n ${DEB_OF[$pkg]:-} ]] || die "package $pkg:arm64 could not be downloaded"
  dpkg-deb -x "${DEB_OF[$pkg]}" "$SYSROOT"
  while IFS= read -r path; do OWNER[$path]=$pkg; done < "${DEB_OF[$pkg]%.deb}.list"
  UNPACKED[$pkg]=1
}

# Absolute symlinks (libfoo.so -> /usr/lib/...) would point into the build host: make them relative.
relativize_symlinks() {
  local link target
  while IFS= read -r -d '' link; do
    target=$(readlink "$link")
    ln -sfn "$(realpath -m --relative-to="${link%/*}" "$SYSROOT$target")" "$link"
  done < <(find "$SYSROOT" -lname '/*' -print0)
}

# DT_NEEDED and DT_RUNPATH/DT_RPATH of sysroot objects, read with one readelf call per batch.
declare -A NEEDED_OF=() RUNPATH_OF=()
read_dynamic() {
  local files=() obj line current="" dir
  for obj in "$@"; do
    [[ -n ${NEEDED_OF[$obj]+set} ]] && continue
    NEEDED_OF[$obj]=""
    RUNPATH_OF[$obj]=""
    files+=("$SYSROOT/$obj")
  done
  [[ ${#files[@]} -eq 0 ]] && return 0
  local re_file='^File: (.*)$' re_needed='\(NEEDED\).*\[(.*)\]' re_runpath='\(R(UN)?PATH\).*\[(.*)\]'
  # readelf names each file only when given several.
  [[ ${#files[@]} -eq 1 ]] && current=${files[0]#"$SYSROOT"/}
  while IFS= read -r line; do
    if [[ $line =~ $re_file ]]; then
      current=${BASH_REMATCH[1]#"$SYSROOT"/}
    elif [[ $line =~ $re_needed ]]; then
      NEEDED_OF[$current]+="${BASH_REMATCH[1]} "
    elif [[ $line =~ $re_runpath ]]; then
      IFS=: read -r -a dirs <<< "${BASH_REMATCH[2]}"
      # shellcheck disable=SC2016  # the literal token $ORIGIN
      for dir in "${dirs[@]}"; do
        dir=${dir//'${ORIGIN}'/${current%/*}}
        dir=${dir//'$ORIGIN'/${current%/*}}
        RUNPATH_OF[$current]+="${dir#/} "
      done
    fi
  done < <(readelf -d -- "${files[@]}" 2>/dev/null || true)
}

# soname [requiring object] -> FOUND: the sysroot-relative path the arm64 loader finds, or "".
find_soname() {
  local d runpath=()
  [[ -n ${2:-} ]] && read -r -a runpath <<< "${RUNPATH_OF[$2]:-}"
  FOUND=""
  for d in "${runpath[@]}" "${LIB_DIRS[@]}"; do
    if [[ -e $SYSROOT/$d/$1 ]]; then FOUND=$d/$1; return 0; fi
  done
}

# Walks the DT_NEEDED graph from the root packages' shared objects, level by level. MISSING gets,
# for each soname that does not resolve, the packages whose objects need it.
declare -A MISSING=()
walk() {
  MISSING=()
  local -A seen=()
  local frontier=() next obj soname
  for obj in "${!OWNER[@]}"; do
    case $obj in
      */$TRIPLET/*.so | */$TRIPLET/*.so.*) ;;
      *) continue ;;
    esac
    [[ -n ${ROOT_SET[${OWNER[$obj]}]:-} && -f $SYSROOT/$obj && ! -L $SYSROOT/$obj ]] &&
      frontier+=("$obj")
  done
  while [[ ${#frontier[@]} -gt 0 ]]; do
    read_dynamic "${frontier[@]}"
    next=()
    for obj in "${frontier[@]}"; do
      [[ -n ${seen[$obj]:-} ]] && continue
      seen[$obj]=1
      for soname in ${NEEDED_OF[$obj]}; do
        find_soname "$soname" "$obj"
        if [[ -z $FOUND ]]; then
          MISSING[$soname]+="${OWNER[$obj]:-?} "
        elif [[ -z ${seen[$FOUND]:-} ]]; then
          next+=("$FOUND")
        fi
      done
    done
    frontier=("${next[@]}")
  done
  CLOSURE_SIZE=${#seen[@]}
}

# soname -> PROVIDER ("package path"): the cached .deb, among the packages that need the soname and
# their Depends, that ships it; or "".
find_provider() {
  local soname=$1 line pkg needer dep
  local -A candidate=()
  for needer in ${MISSING[$soname]}; do
    candidate[$needer]=1  # a package may keep a library of its own outside the loader's path
    for dep in ${DEPS_OF[$needer]:-}; do candidate[$dep]=1; done
  done
  PROVIDER=""
  while IFS= read -r line; do
    pkg=${line%% *}
    if [[ -n $pkg && -n ${candidate[$pkg]:-} ]]; then PROVIDER=$line; return 0; fi
  done <<< "${SHIPS[$soname]:-}"
}

start=$SECONDS
# Built beside the final directory and swapped in at the end, so that a build using the old
# sysroot never sees a half-made one.
FINAL_SYSROOT=$SYSROOT
SYSROOT=$FINAL_SYSROOT.partial
log "building $FINAL_SYSROOT"
mkdir -p "$DEB_CACHE"
rm -rf "$SYSROOT"
mkdir -p "$SYSROOT"
index_cache

declare -A ROOT_SET=()
for p in "${ROOT_PACKAGES[@]}"; do ROOT_SET[$p]=1; done
download "${ROOT_PACKAGES[@]}"
for p in "${ROOT_PACKAGES[@]}"; do unpack "$p"; done
relativize_symlinks
log "unpacked ${#ROOT_PACKAGES[@]} root packages"

# Each pass resolves what it can from the cache first (a rebuild downloads nothing), then downloads
# the Depends of the packages that need the rest, in one batch.
pass=0
while :; do
  pass=$((pass + 1))
  walk
  [[ ${#MISSING[@]} -eq 0 ]] && break
  log "pass $pass: ${#MISSING[@]} soname(s) to resolve"
  unresolved=()
  for soname in "${!MISSING[@]}"; do
    find_provider "$soname"
    [[ -n $PROVIDER ]] || unresolved+=("$soname")
  done
  if [[ ${#unresolved[@]} -gt 0 ]]; then
    wanted=()
    for soname in "${unresolved[@]}"; do
      # shellcheck disable=SC2206  # DEPS_OF holds space-separated package names
      for needer in ${MISSING[$soname]}; do wanted+=(${DEPS_OF[$needer]:-}); done
    done
    download "${wanted[@]}"
  fi
  links=()
  for soname in "${!MISSING[@]}"; do
    find_provider "$soname"
    [[ -n $PROVIDER ]] || die "no arm64 package ships $soname (needed by: ${MISSING[$soname]% })"
    unpack "${PROVIDER%% *}"
    links+=("${PROVIDER#* }")
  done
  relativize_symlinks
  # A library that its package keeps outside the loader's directories (the BLAS and LAPACK
  # alternatives live in usr/lib/<triplet>/blas/ and lapack/) is linked into usr/lib/<triplet>.
  for path in "${links[@]}"; do
    find_soname "${path##*/}"
    [[ -n $FOUND ]] && continue
    ln -sfn "$(realpath -m --relative-to="$SYSROOT/usr/lib/$TRIPLET" "$SYSROOT/$path")" \
      "$SYSROOT/usr/lib/$TRIPLET/${path##*/}"
    OWNER[usr/lib/$TRIPLET/${path##*/}]=${OWNER[$path]}
  done
  [[ $pass -lt 50 ]] || die "the dependency walk does not converge"
done

rm -rf "$SYSROOT/usr/share/doc" "$SYSROOT/usr/share/man" "$SYSROOT/usr/share/lintian"
[[ -e $SYSROOT/lib/ld-linux-aarch64.so.1 ]] || die "the sysroot has no lib/ld-linux-aarch64.so.1"
echo "$STAMP_KEY" > "$SYSROOT/${STAMP##*/}"
rm -rf "$FINAL_SYSROOT.old"
[[ -d $FINAL_SYSROOT ]] && mv "$FINAL_SYSROOT" "$FINAL_SYSROOT.old"
mv "$SYSROOT" "$FINAL_SYSROOT"
rm -rf "$FINAL_SYSROOT.old"
SYSROOT=$FINAL_SYSROOT
log "done in $((SECONDS - start)) s: ${#UNPACKED[@]} packages, $CLOSURE_SIZE shared objects," \
  "$(du -sh "$SYSROOT" | cut -f1)"
