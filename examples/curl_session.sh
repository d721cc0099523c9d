#!/usr/bin/env bash
# A curl session with the manhattan-mesh service: health, formats, upload (waiting
# for the result), the job, GLB and USDZ downloads, a conditional GET (304), delete.
#
#   examples/curl_session.sh [BASE_URL] [INPUT]
#
# Settings, as arguments or environment variables:
#   BASE_URL     the service (default http://127.0.0.1:8000)
#   INPUT        a depth map or a point cloud (required)
#   INTRINSICS   fx,fy,cx,cy in pixels, for a depth map (optional)
#   DEPTH_SCALE  raw depth units per metre, for a depth map (optional)
#   API_KEY      sent as "Authorization: Bearer ..." (optional; shown masked)
#   OUT          where the downloads go (default ./curl-session)
#
# Each command is echoed ("$ curl ...") before it runs. Needs curl and python3
# (python3 reads the JSON; jq would do as well).
set -euo pipefail

BASE_URL=${1:-${BASE_URL:-http://127.0.0.1:8000}}
INPUT=${2:-${INPUT:-}}
INTRINSICS=${INTRINSICS:-}
DEPTH_SCALE=${DEPTH_SCALE:-}
API_KEY=${API_KEY:-}
OUT=${OUT:-./curl-session}
BASE_URL=${BASE_URL%/}

if [[ -z "$INPUT" ]]; then
    echo "usage: $0 [BASE_URL] INPUT   (or set BASE_URL and INPUT)" >&2
    exit 2
fi
mkdir -p "$OUT"

# Quote an argument for display the way a reader would type it.
quote() {
    if [[ $1 =~ ^[A-Za-z0-9_./:=@,%+-]+$ ]]; then
        printf '%s' "$1"
    else
        printf "'%s'" "${1//\'/\'\\\'\'}"
    fi
}

# Echo a command (with the API key masked), then run it.
run() {
    local line="$" arg
    for arg in "$@"; do
        line+=" $(quote "$arg")"
    done
    if [[ -n "$API_KEY" ]]; then
        line=${line//"$API_KEY"/\$API_KEY}
    fi
    printf '\n%s\n' "$line"
    "$@"
}

# Print one field of a JSON file: json FILE 'python expression over d'.
json() {
    python3 -c 'import json, sys; d = json.load(open(sys.argv[1])); print(eval(sys.argv[2]))' "$1" "$2"
}

CURL=(curl -sS)
if [[ -n "$API_KEY" ]]; then
    CURL+=(-H "Authorization: Bearer $API_KEY")
fi

# 1. Liveness, and what can be downloaded.
run "${CURL[@]}" "$BASE_URL/healthz"
echo
run "${CURL[@]}" -o "$OUT/formats.json" "$BASE_URL/v1/formats"
echo "exports: $(json "$OUT/formats.json" '", ".join(f["name"] for f in d["exports"])')"

# 2. Upload, waiting up to 60 s for the result (201 when done, 202 when still queued).
FORM=(-F "file=@$INPUT")
[[ -n "$INTRINSICS" ]] && FORM+=(-F "intrinsics=$INTRINSICS")
[[ -n "$DEPTH_SCALE" ]] && FORM+=(-F "depth_scale=$DEPTH_SCALE")
run "${CURL[@]}" -D - -o "$OUT/job.json" -H "Prefer: wait=60" "${FORM[@]}" \
    "$BASE_URL/v1/reconstructions"
if [[ $(json "$OUT/job.json" '"id" in d') != True ]]; then
    echo "upload refused:" >&2
    cat "$OUT/job.json" >&2
    echo >&2
    exit 1
fi
JOB_ID=$(json "$OUT/job.json" 'd["id"]')
JOB_URL="$BASE_URL/v1/reconstructions/$JOB_ID"
echo "job id: $JOB_ID"

# 3. The job: poll while it is still queued or running, then show the scene.
run "${CURL[@]}" -o "$OUT/job.json" "$JOB_URL"
while [[ $(json "$OUT/job.json" 'd["status"]') =~ ^(queued|running)$ ]]; do
    sleep 1
    "${CURL[@]}" -o "$OUT/job.json" "$JOB_URL"
done
json "$OUT/job.json" '"status: %s, stage: %s, %.0f ms" % (d["status"], d["stage"], d["timings_ms"].get("total_ms", 0))'
if [[ $(json "$OUT/job.json" 'd["status"]') != succeeded ]]; then
    json "$OUT/job.json" 'json.dumps(d["error"], indent=2)' >&2
    exit 1
fi
json "$OUT/job.json" '"walls: %d, objects: %d, floor at %+.3f m" % (len(d["scene"]["walls"]), len(d["scene"]["objects"]), d["scene"]["floor"]["height"])'

# 4. Downloads (curl -OJ would take the name from Content-Disposition; -o is explicit).
run "${CURL[@]}" -D "$OUT/glb.headers" -o "$OUT/scene.glb" "$JOB_URL/exports/glb"
cat "$OUT/glb.headers"
run "${CURL[@]}" -D - -o "$OUT/scene.usdz" "$JOB_URL/exports/usdz"
run ls -l "$OUT/scene.glb" "$OUT/scene.usdz"

# 5. The export again, conditional on its ETag: 304 Not Modified, no body.
ETAG=$(grep -i '^etag:' "$OUT/glb.headers" | cut -d' ' -f2- | tr -d '\r')
run "${CURL[@]}" -D - -o /dev/null -H "If-None-Match: $ETAG" "$JOB_URL/exports/glb"

# 6. Delete the job; afterwards it is a 404 (a problem+json document).
run "${CURL[@]}" -X DELETE -o /dev/null -w 'HTTP %{http_code}\n' "$JOB_URL"
run "${CURL[@]}" "$JOB_URL"
echo
