#!/usr/bin/env bash
# Inside the guest: the host directories run.sh exported a second time (read-only, one
# 9p device each, listed in OUT/cache as "TAG DIR [SUBDIR...]") mounted with the
# guest's page cache (9p cache=loose) over their places, DIR or only its SUBDIRs.
# The root's 9p mount has no cache: every stat and read of an import crosses the
# emulated virtio link (measured: `python -c pass` 2.8 s, `import can` 13.5 s; cached
# 1.1 s and 3.8 s). Nothing there changes while the guest runs, which loose caching
# needs; what the guest writes goes to OUT, /tmp and /run.
#   guest-cache.sh OUT
set -u
while read -r tag dir subdirs; do
  at=/run/smofc-cache/$tag
  mkdir -p "$at"
  if ! mount -t 9p -o ro,trans=virtio,version=9p2000.L,access=any,msize=524288,cache=loose "$tag" "$at"; then
    echo "guest-cache: $dir stays uncached (mount $tag failed)" >&2
    continue
  fi
  if [ -z "$subdirs" ]; then
    mount --bind "$at" "$dir"
  else
    for s in $subdirs; do [ -d "$at/$s" ] && mount --bind "$at/$s" "$dir/$s"; done
  fi
done < "$1/cache"
