-- Companion-loss failsafe for ArduPlane: ArduPlane keeps flying the last GUIDED targets
-- (43000-43002) for ever when the companion that sent them dies, and its own GCS failsafe
-- watches only the ground station. This script watches the companion's HEARTBEAT (from
-- this vehicle's system id, component CWD_COMPID, 191 = MAV_COMP_ID_ONBOARD_COMPUTER) and,
-- after CWD_TIMEOUT seconds in GUIDED without one, switches to the CWD_ACTION mode
-- (12 LOITER, 11 RTL). A companion heard again takes the aircraft back itself (it asks for
-- GUIDED); the script never does. Until the companion has been heard once since boot the
-- script stays out of the way: GUIDED then belongs to whoever asked for it (a ground station).
--
-- Install: copy this file to the autopilot's APM/scripts/ (SD card, or MAVFTP), set
-- SCR_ENABLE = 1, reboot, then set CWD_TIMEOUT / CWD_ACTION as wanted. It says
-- "CWD: companion watchdog on" at boot.
-- Parameters (created by the script, table key 73, prefix CWD_):
--   CWD_ENABLE   1: watch, 0: off
--   CWD_TIMEOUT  seconds in GUIDED without the companion's heartbeat before the action
--   CWD_ACTION   the mode to switch to (ArduPlane mode number: 12 LOITER, 11 RTL)
--   CWD_COMPID   the companion's MAVLink component id
--   CWD_SYSID    the companion's system id, 0 = this vehicle's own (MAV_SYSID)

local TABLE_KEY = 73
local MODE_GUIDED = 15
local HEARTBEAT = 0
local PERIOD_MS = 100

assert(param:add_table(TABLE_KEY, "CWD_", 5), "CWD: could not add the parameter table")
assert(param:add_param(TABLE_KEY, 1, "ENABLE", 1), "CWD: could not add CWD_ENABLE")
assert(param:add_param(TABLE_KEY, 2, "TIMEOUT", 5), "CWD: could not add CWD_TIMEOUT")
assert(param:add_param(TABLE_KEY, 3, "ACTION", 12), "CWD: could not add CWD_ACTION")
assert(param:add_param(TABLE_KEY, 4, "COMPID", 191), "CWD: could not add CWD_COMPID")
assert(param:add_param(TABLE_KEY, 5, "SYSID", 0), "CWD: could not add CWD_SYSID")

mavlink:init(8, 1)
mavlink:register_rx_msgid(HEARTBEAT)

local last_heard_ms = nil      -- the companion's last heartbeat
local guided_since_ms = nil    -- when the vehicle entered GUIDED
local tripped = false

local function own_sysid()
  local id = param:get("MAV_SYSID") or param:get("SYSID_THISMAV")
  return id or 1
end

local function companion_heartbeats()
  -- the message as ArduPilot hands it to scripts: checksum (2), magic, len, incompat,
  -- compat, seq, sysid, compid, msgid (3 bytes), payload
  local want_sys = param:get("CWD_SYSID")
  if want_sys == nil or want_sys == 0 then
    want_sys = own_sysid()
  end
  local want_comp = param:get("CWD_COMPID")
  while true do
    local msg = mavlink:receive_chan()
    if msg == nil then
      return
    end
    local sysid, compid = string.unpack("<BB", msg, 8)
    if sysid == want_sys and compid == want_comp then
      last_heard_ms = millis()
      if tripped then
        gcs:send_text(6, "CWD: companion heard again")
      end
    end
  end
end

local function update()
  companion_heartbeats()
  if param:get("CWD_ENABLE") ~= 1 then
    return update, PERIOD_MS
  end
  local now = millis()
  if vehicle:get_mode() ~= MODE_GUIDED or not arming:is_armed() then
    guided_since_ms = nil
    tripped = false
    return update, PERIOD_MS
  end
  if guided_since_ms == nil then
    guided_since_ms = now
  end
  if last_heard_ms == nil then
    return update, PERIOD_MS      -- no companion yet: nothing to lose
  end
  -- silent since the later of its last heartbeat and the entry into GUIDED
  local since = guided_since_ms
  if last_heard_ms > since then
    since = last_heard_ms
  end
  local timeout_ms = (param:get("CWD_TIMEOUT") or 5) * 1000
  if not tripped and (now - since):tofloat() > timeout_ms then
    local action = math.floor(param:get("CWD_ACTION") or 12)
    if vehicle:set_mode(action) then
      tripped = true
      -- millis() is a uint32_t userdata: :tofloat() for arithmetic with plain numbers
      gcs:send_text(2, string.format("CWD: companion lost %.1f s in GUIDED: mode %d",
                                     (now - since):tofloat() / 1000.0, action))
    end
  end
  return update, PERIOD_MS
end

gcs:send_text(6, "CWD: companion watchdog on")
return update, 1000
