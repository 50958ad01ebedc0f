#!/bin/sh
# Guest side of selftest.sh (busybox sh inside the HIL VM): 200 generated frames and one
# fixed frame on vcan0 must all reach a raw-socket reader.
set -eu

candump -L vcan0 > /tmp/bus.log &
dump=$!
# Send only once candump's socket is registered, or early frames are lost.
i=0
until grep -q '^ *vcan0 .* raw$' /proc/net/can/rcvlist_all 2>/dev/null; do
  i=$((i + 1))
  [ "$i" -lt 200 ] || { echo "HIL-SELFTEST candump did not start"; exit 1; }
  sleep 0.05
done

cangen vcan0 -n 200 -g 1 -I 123
cansend vcan0 101#1122334455667788
# vcan delivers synchronously; the pause only lets candump drain its socket.
sleep 0.5
kill -TERM "$dump"
wait "$dump" || true

n=$(grep -c ' vcan0 ' /tmp/bus.log || true)
echo "HIL-SELFTEST frames=$n"
grep -q ' vcan0 101#1122334455667788$' /tmp/bus.log || { echo "HIL-SELFTEST cansend frame missing"; exit 1; }
[ "$n" -eq 201 ]
