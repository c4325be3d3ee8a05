-- Wireshark / tshark dissector for wsrn's smart-object protocol (docs/protocol.md, sections 4 and 7).
--
-- The messages ride in ordinary IEEE 802.15.4 data frames; this registers a heuristic
-- dissector on the 802.15.4 payload ("wpan"). Byte 0 of every message is version (high
-- nibble, 1) and type (low nibble): 1 HELLO, 2 SYNC, 3 RSSI_GET, 4 RSSI_REPORT,
-- 6 DESCRIPTOR_REQUEST, 7 DESCRIPTOR_DATA. Multi-byte fields are little-endian.
--
-- Use:  wireshark -X lua_script:tools/wireshark/wsrn.lua runs/indoor-1/radio.pcap
--       tshark -X lua_script:tools/wireshark/wsrn.lua -r radio.pcap -Y wsrn.sync -T fields -e wsrn.sync.rendezvous_us
-- or copy this file into Wireshark's personal Lua plugins folder (Help > About > Folders).

local wsrn = Proto("wsrn", "wsrn smart-object protocol")

local TYPES = { [1] = "HELLO", [2] = "SYNC", [3] = "RSSI_GET", [4] = "RSSI_REPORT",
                [6] = "DESCRIPTOR_REQUEST", [7] = "DESCRIPTOR_DATA" }

local f = {
  version = ProtoField.uint8("wsrn.version", "Version", base.DEC),
  type = ProtoField.uint8("wsrn.type", "Type", base.DEC, TYPES),
  hello_seq = ProtoField.uint8("wsrn.hello.seq", "HELLO counter", base.DEC),
  size_x = ProtoField.uint16("wsrn.hello.size_x_mm", "Size x (mm)", base.DEC),
  size_y = ProtoField.uint16("wsrn.hello.size_y_mm", "Size y (mm)", base.DEC),
  size_z = ProtoField.uint16("wsrn.hello.size_z_mm", "Size z (mm)", base.DEC),
  name = ProtoField.string("wsrn.hello.name", "Name", base.UNICODE),
  profile = ProtoField.string("wsrn.hello.profile", "Profile", base.UNICODE),
  info = ProtoField.bytes("wsrn.hello.info", "Info"),
  sync_tmp = ProtoField.uint8("wsrn.sync.tmp_addr", "Temporary Address", base.DEC),
  sync_rv = ProtoField.uint32("wsrn.sync.rendezvous_us", "Rendezvous Time (us)", base.DEC),
  get_round = ProtoField.uint16("wsrn.get.round", "Round", base.DEC),
  get_next = ProtoField.uint8("wsrn.get.next_channel", "Next channel", base.DEC),
  get_slot = ProtoField.uint32("wsrn.get.slot_us", "Slot (us)", base.DEC),
  get_count = ProtoField.uint8("wsrn.get.count", "Addresses", base.DEC),
  get_order = ProtoField.uint8("wsrn.get.order", "Slot owner", base.DEC),
  rep_tmp = ProtoField.uint8("wsrn.report.tmp_addr", "Reporter", base.DEC),
  rep_round = ProtoField.uint16("wsrn.report.round", "Round", base.DEC),
  rep_next = ProtoField.uint8("wsrn.report.next_channel", "Next channel", base.DEC),
  rep_count = ProtoField.uint8("wsrn.report.count", "Entries", base.DEC),
  rep_rssi = ProtoField.int8("wsrn.report.rssi_dbm", "RSSI (dBm)", base.DEC),
  rep_missing = ProtoField.uint8("wsrn.report.not_heard", "Not heard (entry index)", base.DEC),
  req_flags = ProtoField.uint8("wsrn.request.flags", "Flags", base.HEX),
  req_tail = ProtoField.bool("wsrn.request.tail", "Tail (every fragment from first + 8 L on)", 8, nil, 0x01),
  req_first = ProtoField.uint16("wsrn.request.first", "First fragment", base.DEC),
  req_len = ProtoField.uint8("wsrn.request.bitmap_bytes", "Bitmap bytes", base.DEC),
  req_bitmap = ProtoField.bytes("wsrn.request.bitmap", "Bitmap"),
  req_wanted = ProtoField.uint16("wsrn.request.wanted", "Fragments wanted in the bitmap", base.DEC),
  data_index = ProtoField.uint16("wsrn.data.index", "Fragment", base.DEC),
  data_left = ProtoField.uint16("wsrn.data.left", "Frames left in the burst", base.DEC),
  data_total = ProtoField.uint32("wsrn.data.total_bytes", "Cloud bytes", base.DEC),
  data_frags = ProtoField.uint16("wsrn.data.fragments", "Data fragments", base.DEC),
  data_fbytes = ProtoField.uint8("wsrn.data.fragment_bytes", "Fragment bytes", base.DEC),
  data_crc = ProtoField.uint32("wsrn.data.crc32", "Cloud CRC-32", base.HEX),
  data_chunk = ProtoField.bytes("wsrn.data.chunk", "Chunk"),
}
wsrn.fields = {}
for _, v in pairs(f) do table.insert(wsrn.fields, v) end

local e_malformed = ProtoExpert.new("wsrn.malformed", "Malformed wsrn message", expert.group.MALFORMED,
                                    expert.severity.ERROR)
wsrn.experts = { e_malformed }

-- Expected length of the message in buf, or nil when it cannot be a wsrn message.
local function message_length(buf)
  local n = buf:len()
  if n < 1 then return nil end
  local b0 = buf(0, 1):uint()
  local version, kind = math.floor(b0 / 16), b0 % 16
  if version ~= 1 or TYPES[kind] == nil then return nil end
  if kind == 1 then
    if n < 9 then return nil end
    local name_len = buf(8, 1):uint()
    if n < 10 + name_len then return nil end
    local prof_len = buf(9 + name_len, 1):uint()
    if n < 11 + name_len + prof_len then return nil end
    return 11 + name_len + prof_len + buf(10 + name_len + prof_len, 1):uint()
  elseif kind == 2 then return 6
  elseif kind == 3 then
    if n < 9 then return nil end
    return 9 + buf(8, 1):uint()
  elseif kind == 4 then
    if n < 6 then return nil end
    return 6 + buf(5, 1):uint()
  elseif kind == 6 then
    if n < 5 then return nil end
    return 5 + buf(4, 1):uint()
  elseif kind == 7 then
    if n < 5 then return nil end
    if buf(1, 2):le_uint() == 0 then return 16 end
    return n -- a chunk: the rest of the payload
  end
end

function wsrn.dissector(buf, pinfo, tree)
  local n = buf:len()
  local need = message_length(buf)
  if need == nil then return 0 end
  local b0 = buf(0, 1):uint()
  local kind = b0 % 16
  pinfo.cols.protocol = "wsrn"
  local t = tree:add(wsrn, buf(), "wsrn " .. TYPES[kind])
  t:add(f.version, buf(0, 1), math.floor(b0 / 16))
  t:add(f.type, buf(0, 1), kind)
  if need ~= n then
    t:add_proto_expert_info(e_malformed, string.format("length %d, the fields say %d", n, need))
    pinfo.cols.info = TYPES[kind] .. " (malformed)"
    return n
  end
  local info
  if kind == 1 then
    local name_len = buf(8, 1):uint()
    local prof_len = buf(9 + name_len, 1):uint()
    local info_len = buf(10 + name_len + prof_len, 1):uint()
    t:add(f.hello_seq, buf(1, 1))
    t:add_le(f.size_x, buf(2, 2)); t:add_le(f.size_y, buf(4, 2)); t:add_le(f.size_z, buf(6, 2))
    local name, profile = "", ""
    if name_len > 0 then t:add(f.name, buf(9, name_len)); name = buf(9, name_len):string(ENC_UTF_8) end
    if prof_len > 0 then
      t:add(f.profile, buf(10 + name_len, prof_len)); profile = buf(10 + name_len, prof_len):string(ENC_UTF_8)
    end
    if info_len > 0 then t:add(f.info, buf(11 + name_len + prof_len, info_len)) end
    info = string.format("HELLO %q (%s) #%d", name, profile, buf(1, 1):uint())
  elseif kind == 2 then
    t:add(f.sync_tmp, buf(1, 1)); t:add_le(f.sync_rv, buf(2, 4))
    info = string.format("SYNC tmp %d, RV %d us", buf(1, 1):uint(), buf(2, 4):le_uint())
  elseif kind == 3 then
    local k = buf(8, 1):uint()
    t:add_le(f.get_round, buf(1, 2)); t:add(f.get_next, buf(3, 1)); t:add_le(f.get_slot, buf(4, 4))
    t:add(f.get_count, buf(8, 1))
    for i = 0, k - 1 do t:add(f.get_order, buf(9 + i, 1)) end
    info = string.format("RSSI_GET round %d, %d slots, next ch %d", buf(1, 2):le_uint(), k, buf(3, 1):uint())
  elseif kind == 4 then
    local m = buf(5, 1):uint()
    t:add(f.rep_tmp, buf(1, 1)); t:add_le(f.rep_round, buf(2, 2)); t:add(f.rep_next, buf(4, 1))
    t:add(f.rep_count, buf(5, 1))
    for i = 0, m - 1 do
      if buf(6 + i, 1):uint() == 0x80 then t:add(f.rep_missing, buf(6 + i, 1), i)
      else t:add(f.rep_rssi, buf(6 + i, 1)) end
    end
    info = string.format("RSSI_REPORT from %d, round %d, %d entries", buf(1, 1):uint(), buf(2, 2):le_uint(), m)
  elseif kind == 6 then
    local l = buf(4, 1):uint()
    local ft = t:add(f.req_flags, buf(1, 1)); ft:add(f.req_tail, buf(1, 1))
    t:add_le(f.req_first, buf(2, 2)); t:add(f.req_len, buf(4, 1))
    local wanted = 0
    if l > 0 then
      t:add(f.req_bitmap, buf(5, l))
      for i = 0, l - 1 do
        local b = buf(5 + i, 1):uint()
        while b > 0 do wanted = wanted + (b % 2); b = math.floor(b / 2) end
      end
    end
    t:add(f.req_wanted, buf(4, 1), wanted)
    info = string.format("DESCRIPTOR_REQUEST first %d, %d in bitmap%s", buf(2, 2):le_uint(), wanted,
                         (buf(1, 1):uint() % 2 == 1) and ", tail" or "")
  elseif kind == 7 then
    local idx = buf(1, 2):le_uint()
    t:add_le(f.data_index, buf(1, 2)); t:add_le(f.data_left, buf(3, 2))
    if idx == 0 then
      t:add_le(f.data_total, buf(5, 4)); t:add_le(f.data_frags, buf(9, 2)); t:add(f.data_fbytes, buf(11, 1))
      t:add_le(f.data_crc, buf(12, 4))
      info = string.format("DESCRIPTOR_DATA header: %d bytes in %d fragments", buf(5, 4):le_uint(), buf(9, 2):le_uint())
    else
      t:add(f.data_chunk, buf(5, n - 5))
      info = string.format("DESCRIPTOR_DATA fragment %d (%d bytes)", idx, n - 5)
    end
  end
  pinfo.cols.info = info
  return n
end

local function heuristic(buf, pinfo, tree)
  if message_length(buf) ~= buf:len() then return false end
  wsrn.dissector(buf, pinfo, tree)
  return true
end

wsrn:register_heuristic("wpan", heuristic)
