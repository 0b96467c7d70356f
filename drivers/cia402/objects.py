"""Every CiA 301 / CiA 402 number hobsync uses, named once.

Pure data: object-dictionary indices, data-type codes, COB-ID bases of the predefined
connection set, NMT states and commands, statusword / controlword bits and commands, the
EMCY codes the simulator sends, SDO abort codes.  The driver
(:mod:`hobsync.drivers.cia402`), the simulator (:mod:`hobsync.simulators.cia402`) and the
EDS writer (:mod:`hobsync.simulators.cia402_eds`) all use these names; no other module
writes one of these numbers as a literal (a test checks).

Sources: CiA 301 (communication profile: objects 0x1000..0x1FFF, COB-IDs, NMT, EMCY) and
CiA 402 / IEC 61800-7-201 (drive profile: objects 0x6000..0x67FF, tables 28 and 30 for the
controlword and statusword).
"""

from __future__ import annotations

from hobsync.drivers.base import Mode

# -- data types (CiA 301 table 44: object-dictionary indices 0x0001..0x001F) ---------------
INTEGER8 = 0x0002
INTEGER16 = 0x0003
INTEGER32 = 0x0004
UNSIGNED8 = 0x0005
UNSIGNED16 = 0x0006
UNSIGNED32 = 0x0007
VISIBLE_STRING = 0x0009

UINT16_MAX = 0xFFFF
UINT32_MAX = 0xFFFFFFFF
INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1

# -- CiA 301 communication objects -----------------------------------------------------------
DEVICE_TYPE = 0x1000  #: low 16 bits: the device profile number (402)
ERROR_REGISTER = 0x1001
COB_ID_SYNC_OBJECT = 0x1005
COMM_CYCLE_PERIOD = 0x1006  #: SYNC period, µs
MANUFACTURER_DEVICE_NAME = 0x1008
COB_ID_EMCY_OBJECT = 0x1014
CONSUMER_HEARTBEAT = 0x1016  #: sub 1: master node id << 16 | timeout ms
PRODUCER_HEARTBEAT = 0x1017  #: heartbeat period, ms
IDENTITY = 0x1018
RPDO_COMM = 0x1400  #: RPDO communication parameter of PDO 1 (PDO n: + n - 1)
RPDO_MAPPING = 0x1600
TPDO_COMM = 0x1800
TPDO_MAPPING = 0x1A00
PDO_PARAMETERS_LAST = 0x1BFF  #: last index of the PDO parameter range (0x1400..0x1BFF)

DEVICE_PROFILE_MASK = 0xFFFF  #: the part of 0x1000 that names the device profile
DEVICE_PROFILE_DRIVE = 402  #: CiA 402 drives and motion control
DEVICE_TYPE_SERVO = (0x0002 << 16) | DEVICE_PROFILE_DRIVE  #: 0x1000 of a servo drive

#: 0x1001 error register bits
ERR_REG_GENERIC = 1 << 0
ERR_REG_COMMUNICATION = 1 << 4

# -- CiA 402 drive objects ---------------------------------------------------------------------
ABORT_CONNECTION_OPTION = 0x6007
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION = 0x605A
FAULT_REACTION_OPTION = 0x605E
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
FOLLOWING_ERROR_WINDOW = 0x6065
VELOCITY_ACTUAL = 0x606C
TARGET_POSITION = 0x607A
QUICK_STOP_DECELERATION = 0x6085  #: the drive-model parameter ``quick_stop_decel_rad_s2``
HOMING_METHOD = 0x6098
VELOCITY_OFFSET = 0x60B1
INTERPOLATION_PERIOD = 0x60C2  #: sub 1 value, sub 2 power-of-ten index
FOLLOWING_ERROR_ACTUAL = 0x60F4
POSITION_DEMAND = 0x60FC
#: UNSIGNED32; bits 0..2 limit / home switches, 16..31 manufacturer inputs (a tooth-gap probe)
DIGITAL_INPUTS = 0x60FD
DIGITAL_INPUT_FIRST_MANUFACTURER_BIT = 16
DIGITAL_INPUT_LAST_BIT = 31
TARGET_VELOCITY = 0x60FF
SUPPORTED_DRIVE_MODES = 0x6502

#: 0x6502 bit of each mode
MODE_SUPPORT_BIT: dict[Mode, int] = {Mode.PROFILE_VELOCITY: 2, Mode.HOMING: 5, Mode.CSP: 7, Mode.CSV: 8}

# -- COB-IDs (CiA 301 predefined connection set; node-specific ones are base + node id) ----------
COB_NMT = 0x000
COB_SYNC = 0x080
COB_EMCY = 0x080
COB_TPDO1 = 0x180
COB_RPDO1 = 0x200
COB_PDO_STEP = 0x100  #: PDO n: base + (n - 1) * step
COB_SDO_TX = 0x580  #: SDO answers (server -> client)
COB_SDO_RX = 0x600  #: SDO requests (client -> server)
COB_HEARTBEAT = 0x700
COB_ID_MASK = 0x7FF  #: 11-bit identifier
NODE_ID_MASK = 0x7F
PDO_INVALID = 1 << 31  #: COB-ID bit 31 of a PDO communication parameter: PDO disabled
PDO_NUMBERS = (1, 2, 3, 4)


def rpdo_cob_id(number: int, node_id: int) -> int:
    """Predefined-connection-set COB-ID of RPDO ``number`` (1..4) of ``node_id``."""
    return COB_RPDO1 + COB_PDO_STEP * (number - 1) + node_id


def tpdo_cob_id(number: int, node_id: int) -> int:
    """Predefined-connection-set COB-ID of TPDO ``number`` (1..4) of ``node_id``."""
    return COB_TPDO1 + COB_PDO_STEP * (number - 1) + node_id


def tpdo_number(cob_id: int, node_id: int) -> int:
    """The TPDO number of a predefined-connection-set TPDO COB-ID."""
    return (cob_id - COB_TPDO1 - node_id) // COB_PDO_STEP + 1


# -- NMT (CiA 301) ------------------------------------------------------------------------------
NMT_BOOT_UP = 0x00
NMT_STOPPED = 0x04
NMT_OPERATIONAL = 0x05
NMT_PRE_OPERATIONAL = 0x7F
NMT_STATE_MASK = 0x7F  #: heartbeat byte: bit 7 is the toggle bit
NMT_NAMES = {
    NMT_BOOT_UP: "BOOT-UP",
    NMT_STOPPED: "STOPPED",
    NMT_OPERATIONAL: "OPERATIONAL",
    NMT_PRE_OPERATIONAL: "PRE-OPERATIONAL",
}
NMT_CMD_START = 0x01  #: start remote node: to OPERATIONAL
NMT_CMD_STOP = 0x02  #: stop remote node: to STOPPED
NMT_CMD_ENTER_PRE_OPERATIONAL = 0x80
NMT_CMD_RESET_NODE = 0x81
NMT_CMD_RESET_COMMUNICATION = 0x82
NMT_ALL_NODES = 0  #: node id 0 in an NMT command: every node
NMT_COMMAND_NAMES = {
    NMT_CMD_START: "start",
    NMT_CMD_STOP: "stop",
    NMT_CMD_ENTER_PRE_OPERATIONAL: "enter pre-operational",
    NMT_CMD_RESET_NODE: "reset node",
    NMT_CMD_RESET_COMMUNICATION: "reset communication",
}

# -- frame lengths (CiA 301): a frame of another length is malformed ----------------------------
NMT_FRAME_BYTES = 2  #: command specifier, node id
SYNC_FRAME_BYTES_MAX = 1  #: empty, or the SYNC counter
EMCY_FRAME_BYTES = 8  #: error code u16, error register u8, 5 manufacturer bytes
SDO_FRAME_BYTES = 8
HEARTBEAT_FRAME_BYTES = 1  #: NMT state (bit 7: toggle)

# -- object-dictionary areas reset by NMT (CiA 301: reset communication / reset node) -----------
COMMUNICATION_AREA = (0x1000, 0x1FFF)
APPLICATION_AREA = (0x2000, 0x9FFF)  #: manufacturer and device profile areas

# -- statusword 0x6041 bits (CiA 402 table 30) --------------------------------------------------
SW_READY_TO_SWITCH_ON = 1 << 0
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = 1 << 2
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5  #: 1 while quick stop is NOT active
SW_SWITCH_ON_DISABLED = 1 << 6
SW_REMOTE = 1 << 9  #: controlword is processed
SW_TARGET_REACHED = 1 << 10
SW_MODE_BIT12 = 1 << 12  #: CSP/CSV: follows the command value; homing: attained; PV: speed 0
SW_MODE_BIT13 = 1 << 13  #: CSP: following error; homing: homing error

# -- controlword 0x6040 bits and commands (CiA 402 table 28) ------------------------------------
CW_BIT_SWITCH_ON = 1 << 0
CW_BIT_ENABLE_VOLTAGE = 1 << 1
CW_BIT_QUICK_STOP = 1 << 2  #: 0 requests quick stop
CW_BIT_ENABLE_OPERATION = 1 << 3
CW_HOMING_START = 1 << 4  #: homing mode: start homing (rising edge)
CW_FAULT_RESET = 1 << 7  #: acts on the rising edge

CW_DISABLE_VOLTAGE = 0
CW_QUICK_STOP = CW_BIT_ENABLE_VOLTAGE
CW_SHUTDOWN = CW_BIT_ENABLE_VOLTAGE | CW_BIT_QUICK_STOP
CW_SWITCH_ON = CW_SHUTDOWN | CW_BIT_SWITCH_ON  #: also "disable operation" from OPERATION ENABLED
CW_ENABLE_OPERATION = CW_SWITCH_ON | CW_BIT_ENABLE_OPERATION

# -- EMCY codes the simulator sends (the full table with texts: :mod:`.emcy`) ----------------------
EMCY_NO_ERROR = 0x0000
EMCY_OVERCURRENT = 0x2310  #: the default injected fault
EMCY_HEARTBEAT = 0x8130  #: heartbeat or life guard error (the drive lost the master)
EMCY_COMMUNICATION = 0x8100  #: communication, generic (the node left OPERATIONAL by NMT)
EMCY_BUS_OFF_RECOVERED = 0x8140
EMCY_PDO_LENGTH = 0x8210  #: PDO not processed due to length error (fewer bytes than mapped)
EMCY_PDO_LENGTH_EXCEEDED = 0x8220  #: PDO length exceeded (more bytes than mapped; the first are used)
EMCY_SYNC_LENGTH = 0x8240  #: unexpected SYNC data length
EMCY_RPDO_TIMEOUT = 0x8250
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_CLASS_MASK = 0xFF00
EMCY_CLASS_COMMUNICATION = 0x8100
EMCY_CLASS_PROTOCOL = 0x8200
EMCY_CODE_MAX = 0xFFFF

# -- SDO abort codes (CiA 301 table 22) -----------------------------------------------------------
SDO_ABORT_VALUE_RANGE = 0x06090030  #: value range of parameter exceeded
