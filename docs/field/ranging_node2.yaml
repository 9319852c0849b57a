# Ranging node on the laptop of surface node 2: `lbl node ranging --config ranging_node2.yaml`.
# Only the keys that differ from lbl_nodes/config/ranging.yaml (which lists every key with its
# unit and default). See docs/field.md for the wiring and the start-up self-check.

# surface node identifier (1..255), written into every measurement
node_id: 2
# this node's window in the 3 x 4 s ranging cycle, 0-based: node 1 -> 0, node 2 -> 1, node 3 -> 2
slot_index: 1
# deck box (RS-232 through a USB-serial adapter): the adapter's stable name, see `ls -l
# /dev/serial/by-id/` (replace with yours; /dev/ttyUSB0 numbering changes with plug order)
deck_box_url: /dev/serial/by-id/usb-FTDI_FT232R_USB_UART_A10DECK2-if00-port0
# deck box baud rate, bit/s (the box's serial setting)
deck_box_baud: 9600
# GPS 17x HVS (NMEA 0183 through a second USB-serial adapter)
gps_url: /dev/serial/by-id/usb-Prolific_Technology_Inc._USB-Serial_Controller_GPS2-if00-port0
# GPS baud rate, bit/s (GPS 17x factory default 4800)
gps_baud: 4800
# depth of the node's transducer, m, positive down
transponder_depth_m: 2.0
# array origin (the same on every laptop), WGS-84 degrees
origin_latitude_deg: 48.15
origin_longitude_deg: -122.42
# start-up self-check: listen to the GPS at most this long, s (>= 3)
selfcheck_gps_s: 5.0
# start-up self-check: largest |laptop clock - GPS time|, s
clock_tolerance_s: 0.5
