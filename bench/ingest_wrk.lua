-- wrk script of bench/ingest.py: /healthz, or observation POSTs that are each a real ingest.
--
-- wrk -s bench/ingest_wrk.lua URL -- MODE CONFIG THREADS BASE
--   MODE     healthz | single | batch (70 link counts + 30 node observations)
--   CONFIG   a file: line 1 the link ids, line 2 the node ids (space separated), then one
--            "vehicle-id token" line per freshly registered vehicle
--   THREADS  wrk's -t (vehicles are dealt to threads: vehicle i to thread (i - 1) % THREADS)
--   BASE     event time of seq 0, seconds
--
-- Every vehicle belongs to one thread, whose Lua state alone numbers its batches 1, 2, ...: no
-- seq is sent twice, so no POST is a duplicate acknowledgement.  done() prints one line,
-- "WRK_RESULT key=value ...", that bench/ingest.py parses and checks against the server.

local n_threads = 0
local threads = {}

function setup(thread)
   thread:set("tid", n_threads)
   n_threads = n_threads + 1
   table.insert(threads, thread)
end

local function words(line)
   local out = {}
   for w in string.gmatch(line, "%S+") do
      table.insert(out, w)
   end
   return out
end

function init(args)
   mode = args[1]
   local threads_total = tonumber(args[3])
   base = tonumber(args[4])
   sent = 0
   mine = {}
   local file = assert(io.open(args[2], "r"))
   links = words(file:read("*l"))
   nodes = words(file:read("*l"))
   local i = 0
   for line in file:lines() do
      local w = words(line)
      if #w == 2 then
         if i % threads_total == tid then
            table.insert(mine, {
               path = "/v1/vehicles/" .. w[1] .. "/observations",
               headers = {
                  ["Authorization"] = "Bearer " .. w[2],
                  ["Content-Type"] = "application/json",
               },
               seq = 0,
            })
         end
         i = i + 1
      end
   end
   file:close()
   if mode ~= "healthz" and #mine == 0 then
      error("thread " .. tid .. " has no vehicle: register at least THREADS vehicles")
   end
   healthz = wrk.format("GET", "/healthz")
   turn = 0
end

local function single(seq, t)
   local link = links[seq % #links + 1]
   return string.format(
      '{"seq":%d,"event_time":%.6f,"link_counts":[{"link":"%s","pedestrians":%d,'
         .. '"window_s":5.0,"time":%.6f}]}',
      seq, t, link, seq % 4, t
   )
end

local function batch(seq, t)
   local parts = {}
   local ts = string.format("%.6f", t)
   for k = 0, 69 do
      parts[#parts + 1] = '{"link":"' .. links[(seq + k) % #links + 1] .. '","pedestrians":'
         .. ((seq + k) % 5) .. ',"window_s":4.0,"time":' .. ts .. "}"
   end
   local nodes_part = {}
   for k = 0, 29 do
      nodes_part[#nodes_part + 1] = '{"node":"' .. nodes[(seq + k) % #nodes + 1]
         .. '","non_customers":' .. (k % 3) .. ',"window_s":30.0,"time":' .. ts .. "}"
   end
   return '{"seq":' .. seq .. ',"event_time":' .. ts .. ',"link_counts":['
      .. table.concat(parts, ",") .. '],"node_observations":[' .. table.concat(nodes_part, ",")
      .. "]}"
end

function request()
   if mode == "healthz" then
      return healthz
   end
   turn = turn % #mine + 1
   local v = mine[turn]
   v.seq = v.seq + 1
   sent = sent + 1
   local t = base + v.seq * 1e-6
   local body = mode == "single" and single(v.seq, t) or batch(v.seq, t)
   return wrk.format("POST", v.path, v.headers, body)
end

function done(summary, latency, requests)
   local generated = 0
   for _, thread in ipairs(threads) do
      generated = generated + (thread:get("sent") or 0)
   end
   local e = summary.errors
   io.write(string.format(
      "WRK_RESULT requests=%d duration_us=%d generated=%d connect=%d read=%d write=%d "
         .. "status=%d timeout=%d p50_us=%d p99_us=%d\n",
      summary.requests, summary.duration, generated, e.connect, e.read, e.write, e.status,
      e.timeout, latency:percentile(50), latency:percentile(99)
   ))
end
