<?xml version="1.0" encoding="UTF-8"?>
<!--
  Planner stress test: head-on and crossing UAVs, moving obstacles crossing their lines, headings
  along the y axis (theta = +-90 deg, the singular case of y = f(x) plans). Positions were computed
  from local (x east, y north) metres about the Kabul origin with uastb.geo.
-->
<scenario xmlns="urn:uastb:scenario:1" name="crossing">
  <description>
    Stress test of the real-time planner (all values [PROP], designed for this test bed).
    A 6 x 6 km area around the Kabul origin. UAV-1 and UAV-2 start 4 km apart on the same
    east-west line flying head-on (bearings 90 and 270); UAV-3 and UAV-4 fly head-on along the
    north-south line (bearings 0 and 180, model heading exactly +90 / -90 deg), so all four
    converge on the centre at about t = 67 s. Two 300 m obstacles moving at about 10-11 m/s cross
    the area diagonally across the UAVs' lines (M2 appears at t = 30 s); one static 400 m obstacle.
    Two targets. Sensing S1 = I + {2&lt;-1}, S2 = I + {3&lt;-2, 4&lt;-1}: only the union is rooted (at UAV 1).
    Mission: search until the area is searched or the targets are found, loiter 60 s, then fly
    route R in a diamond.
  </description>
  <sim dt_s="0.25" duration_s="1500" seed="7" state_rate_hz="4"/>
  <origin lon_deg="69.184143" lat_deg="34.537651"/>

  <!-- local corners (-3000, -3000), (-3000, 3000), (3000, 3000), (3000, -3000) m -->
  <area>
    <point lon_deg="69.151473" lat_deg="34.510603"/>
    <point lon_deg="69.151452" lat_deg="34.564690"/>
    <point lon_deg="69.216834" lat_deg="34.564690"/>
    <point lon_deg="69.216813" lat_deg="34.510603"/>
  </area>

  <obstacles>
    <!-- M1 from local (-3500, 2500) m moving south-east at (8, -8) m/s = 11.3 m/s -->
    <obstacle id="M1" lon_deg="69.146006" lat_deg="34.560181" radius_m="300"
              velocity_east_mps="8" velocity_north_mps="-8"/>
    <!-- M2 from local (2500, -3500) m moving north-north-west at (-4, 9) m/s = 9.8 m/s, appears at 30 s -->
    <obstacle id="M2" lon_deg="69.211366" lat_deg="34.506097" radius_m="300"
              velocity_east_mps="-4" velocity_north_mps="9" appears_at_s="30"/>
    <!-- S1 static at local (1200, 1200) m -->
    <obstacle id="S1" lon_deg="69.197217" lat_deg="34.548468" radius_m="400"/>
  </obstacles>

  <!-- local (-1500, -1500) and (1800, -1200) m -->
  <targets>
    <target id="T1" name="Target 1 (south-west)" lon_deg="69.167806" lat_deg="34.524128"/>
    <target id="T2" name="Target 2 (south-east)" lon_deg="69.203749" lat_deg="34.526832"/>
  </targets>

  <!-- local (-2000, 0), (2000, 0), (0, -2000), (0, 2000) m -->
  <uavs>
    <uav id="1" name="UAV-1" lon_deg="69.162356" lat_deg="34.537649" bearing_deg="90">
      <limits cruise_mps="30" v_min_mps="22" v_max_mps="40" bank_max_deg="30"/>
    </uav>
    <uav id="2" name="UAV-2" lon_deg="69.205930" lat_deg="34.537649" bearing_deg="270">
      <limits cruise_mps="30" v_min_mps="22" v_max_mps="40" bank_max_deg="30"/>
    </uav>
    <uav id="3" name="UAV-3" lon_deg="69.184143" lat_deg="34.519622" bearing_deg="0">
      <limits cruise_mps="30" v_min_mps="22" v_max_mps="40" bank_max_deg="30"/>
    </uav>
    <uav id="4" name="UAV-4" lon_deg="69.184143" lat_deg="34.555680" bearing_deg="180">
      <limits cruise_mps="30" v_min_mps="22" v_max_mps="40" bank_max_deg="30"/>
    </uav>
  </uavs>

  <sensing switch_period_s="2" schedule="cyclic">
    <!-- S1 = I + {2<-1} -->
    <matrix leader="1 0 0 0">1 0 0 0; 1 1 0 0; 0 0 1 0; 0 0 0 1</matrix>
    <!-- S2 = I + {3<-2, 4<-1} -->
    <matrix leader="1 0 0 0">1 0 0 0; 0 1 0 0; 0 1 1 0; 1 0 0 1</matrix>
    <kc>1 0; 0 1</kc>
  </sensing>

  <!-- diamond: front, left, right, rear; 300 m from the centre -->
  <formation id="diamond4">
    <slot uav="1" along_m="300" cross_m="0"/>
    <slot uav="2" along_m="0" cross_m="300"/>
    <slot uav="3" along_m="0" cross_m="-300"/>
    <slot uav="4" along_m="-300" cross_m="0"/>
  </formation>

  <!-- local (-2500, -1500), (-800, -700), (800, -900), (2500, -300) m; crosses M1's and M2's paths -->
  <route id="R" name="West to east through the obstacle tracks" closed="false" speed_mps="30">
    <waypoint lon_deg="69.156914" lat_deg="34.524126"/>
    <waypoint lon_deg="69.175429" lat_deg="34.531341"/>
    <waypoint lon_deg="69.192857" lat_deg="34.529538"/>
    <waypoint lon_deg="69.211376" lat_deg="34.534944"/>
  </route>

  <mission>
    <phase kind="search" until="either"/>
    <phase kind="loiter" duration_s="60"/>
    <phase kind="formation" route="R" formation="diamond4"/>
  </mission>

  <planner period_s="1" safety_margin_m="100" heading_limit_deg="70" index="length"
           sensing_range_m="3000" uav_separation_m="150"/>
  <control lookahead_m="150" consensus_gain_per_s="0.2" correction_max_mps="10" loiter_radius_m="450"/>
</scenario>
