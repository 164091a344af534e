<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile for lc_predictor nodes: a restarted node is discovered at once.

  Fast DDS announces a new participant 5 times 100 ms apart, then every 3 s. On this machine a
  restarted fused node was ready 0.4-0.9 s after its process started, but the other side saw its
  subscription only after the next periodic announcement: tools/bench_startup.py (node pipeline,
  3 starts each, same load): start to subscribed / to first prediction 3.71 / 4.71 s with the
  defaults, 2.18 / 3.22 s with the initial announcements below alone, 0.61 / 1.61 s with both
  settings below (a periodic announcement every 0.5 s: a missed one costs 0.5 s, not 3 s).
  Use it with  export FASTRTPS_DEFAULT_PROFILES_FILE=<this file>  in every process.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="lc_predictor_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>10</count>
            <period><nanosec>200000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
