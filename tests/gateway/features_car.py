"""A car whose bus has a multiplexed IMU, a J1939 brake controller and CAN FD wheel speeds:
the DBC and rollcan mapping the virtual-bus and SocketCAN tests of those features share.

IMU_MUX (0x300): RollRate with Page = 0, PitchRate with Page = 1, one counter and a
CRC-8 SAE J1850 without data ID. VDC2: J1939 PGN 0xFEC9 (yaw rate, lateral acceleration),
mapped from source address 0x0B only. WHEELS_FD (0x400): 16 bytes of CAN FD with AUTOSAR
E2E profile 5.
"""

from __future__ import annotations

DBC = """VERSION ""
NS_ :
BS_:
BU_: IMU BRAKES
BO_ 768 IMU_MUX: 8 IMU
 SG_ Page M : 0|4@1+ (1,0) [0|15] "" Vector__XXX
 SG_ Counter : 4|4@1+ (1,0) [0|15] "" Vector__XXX
 SG_ RollRate m0 : 8|16@1- (0.01,0) [-300|300] "deg/s" Vector__XXX
 SG_ PitchRate m1 : 8|16@1- (0.01,0) [-300|300] "deg/s" Vector__XXX
 SG_ Crc : 56|8@1+ (1,0) [0|255] "" Vector__XXX
BO_ 2566834443 VDC2: 8 BRAKES
 SG_ YawRate : 24|16@1+ (0.0001220703125,-3.92) [-3.92|3.9236279296875] "rad/s" Vector__XXX
 SG_ LatAccel : 40|16@1+ (0.00048828125,-15.687) [-15.687|15.6875] "m/s2" Vector__XXX
BO_ 1024 WHEELS_FD: 16 BRAKES
 SG_ FL : 0|16@1+ (0.01,0) [0|300] "km/h" Vector__XXX
 SG_ FR : 16|16@1+ (0.01,0) [0|300] "km/h" Vector__XXX
 SG_ Crc16 : 112|16@1+ (1,0) [0|65535] "" Vector__XXX
 SG_ Counter : 96|8@1+ (1,0) [0|255] "" Vector__XXX
BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;
BA_DEF_ BO_  "VFrameFormat" ENUM  "StandardCAN","ExtendedCAN","reserved","J1939PG","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","StandardCAN_FD","ExtendedCAN_FD";
BA_DEF_DEF_  "GenMsgCycleTime" 10;
BA_DEF_DEF_  "VFrameFormat" "StandardCAN";
BA_ "VFrameFormat" BO_ 1024 14;
"""  # noqa: E501 (the DBC's own attribute line)

MAPPING = {
    "messages": {
        "IMU_MUX": {"counter_signal": "Counter", "crc_signal": "Crc", "data_id": "none"},
        "WHEELS_FD": {
            "counter_signal": "Counter",
            "crc_signal": "Crc16",
            "crc_algorithm": "autosar_p05",
            "data_id": 0x1234,
        },
    },
    "inputs": {
        "roll_rate": {"message": "IMU_MUX", "signal": "RollRate", "mux": 0, "unit": "deg/s"},
        "yaw_rate": {"message": "VDC2", "signal": "YawRate", "source_address": 0x0B},
        "ay_m": {"message": "VDC2", "signal": "LatAccel", "source_address": 0x0B},
        "wheel_fl": {"message": "WHEELS_FD", "signal": "FL", "unit": "km/h"},
        "wheel_fr": {"message": "WHEELS_FD", "signal": "FR", "unit": "km/h"},
    },
}
