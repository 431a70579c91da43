<?xml version="1.0" encoding="UTF-8"?>
<!--
  Kabul seed scenario. Numbers from the project's algorithms reference, algorithms.md (section numbers below).
  Bearings are degrees clockwise from north; the model heading is theta = 90 deg - bearing.
-->
<scenario xmlns="urn:uastb:scenario:1" name="kabul">
  <description>
    Seed scenario of the chapter "Cooperative Formation Flying in Autonomous Unmanned Air
    Systems with Application to Training" (Qu group): six UAVs search an 11.4 x 10.2 km area
    over Kabul that holds four 600 m obstacles (chapter values: area corners, obstacle
    centres and radius, UAV start positions and headings of its Table 2, read as bearings).
    Values the chapter does not give are [PROP] replacements from algorithms.md: the triangular
    formation (5.3), formation routes A and B replacing the lost Table 4 (5.4), sensing matrices
    S1-S3 with leader access b = (1,0,0,0,0,0) and Kc = I (5.5), the UAV speed/bank limits,
    sensor footprint and body radius (6), the four target positions, the mission phase
    sequence, and the planner/control/simulation settings.
  </description>
  <sim dt_s="0.25" duration_s="4000" seed="1" state_rate_hz="4"/>
  <!-- 5.1: local tangent plane at the centroid of the four corners -->
  <origin lon_deg="69.184143" lat_deg="34.537651"/>

  <!-- 5.1: corners SW, NW, NE, SE (chapter) -->
  <area>
    <point lon_deg="69.122650" lat_deg="34.491754"/>
    <point lon_deg="69.121734" lat_deg="34.583547"/>
    <point lon_deg="69.246323" lat_deg="34.583034"/>
    <point lon_deg="69.245865" lat_deg="34.492267"/>
  </area>

  <!-- 5.2: obstacle centres and 600 m radius (chapter) -->
  <obstacles>
    <obstacle id="O1" lon_deg="69.23" lat_deg="34.56" radius_m="600"/>
    <obstacle id="O2" lon_deg="69.22" lat_deg="34.52" radius_m="600"/>
    <obstacle id="O3" lon_deg="69.14" lat_deg="34.53" radius_m="600"/>
    <obstacle id="O4" lon_deg="69.18" lat_deg="34.525" radius_m="600"/>
  </obstacles>

  <!-- [PROP] targets at local (x, y) = (-2500, 3500), (2500, 3000), (-2000, -3500), (1000, -500) m,
       converted with uastb.geo; each >= 1.5 km from every obstacle centre and >= 1 km inside the area -->
  <targets>
    <target id="T1" name="Target 1 (north-west)" lon_deg="69.156899" lat_deg="34.569199"/>
    <target id="T2" name="Target 2 (north-east)" lon_deg="69.211385" lat_deg="34.564691"/>
    <target id="T3" name="Target 3 (south-west)" lon_deg="69.162364" lat_deg="34.506098"/>
    <target id="T4" name="Target 4 (centre)" lon_deg="69.195036" lat_deg="34.533143"/>
  </targets>

  <!-- 5.6: start positions and headings (chapter Table 2; 7pi/12, -11pi/12, -5pi/12, pi/12 rad
       read as bearings = 105, -165, -75, 15 deg). [PROP] 6: speed 30 m/s, limits 22-40 m/s,
       bank 30 deg, sensor footprint radius 750 m at 1000 m, body radius 1.5 m -->
  <uavs>
    <uav id="1" name="UAV-1" lon_deg="69.121734" lat_deg="34.537651" alt_m="1000" bearing_deg="105"
         speed_mps="30" sensor_radius_m="750" body_radius_m="1.5">
      <limits cruise_mps="30" v_min_mps="22" v_max_mps="40" bank_max_deg="30"/>
    </uav>
    <uav id="2" name="UAV-2" lon_deg="69.163263" lat_deg="34.583547" alt_m="1000" bearing_deg="-165"
         speed_mps="30" sensor_radius_m="750" body_radius_m="1.5">
      <limits cruise_mps="30" v_min_mps="22" v_max_mps="40" bank_max_deg="30"/>
    </uav>
    <uav id="3" name="UAV-3" lon_deg="69.204793" lat_deg="34.583547" alt_m="1000" bearing_deg="-165"
         speed_mps="30" sensor_radius_m="750" body_radius_m="1.5">
      <limits cruise_mps="30" v_min_mps="22" v_max_mps="40" bank_max_deg="30"/>
    </uav>
    <uav id="4" name="UAV-4" lon_deg="69.246323" lat_deg="34.537651" alt_m="1000" bearing_deg="-75"
         speed_mps="30" sensor_radius_m="750" body_radius_m="1.5">
      <limits cruise_mps="30" v_min_mps="22" v_max_mps="40" bank_max_deg="30"/>
    </uav>
    <uav id="5" name="UAV-5" lon_deg="69.204793" lat_deg="34.491754" alt_m="1000" bearing_deg="15"
         speed_mps="30" sensor_radius_m="750" body_radius_m="1.5">
      <limits cruise_mps="30" v_min_mps="22" v_max_mps="40" bank_max_deg="30"/>
    </uav>
    <uav id="6" name="UAV-6" lon_deg="69.163263" lat_deg="34.491754" alt_m="1000" bearing_deg="15"
         speed_mps="30" sensor_radius_m="750" body_radius_m="1.5">
      <limits cruise_mps="30" v_min_mps="22" v_max_mps="40" bank_max_deg="30"/>
    </uav>
  </uavs>

  <!-- [PROP] 5.5: rows = receivers, columns = sources; only S1 u S2 u S3 is rooted (at UAV 1).
       Leader (virtual UAV / route reference) reaches UAV 1 in every matrix; Kc = I2 -->
  <sensing switch_period_s="2" schedule="cyclic">
    <!-- S1 = I + {2<-1, 4<-2} -->
    <matrix leader="1 0 0 0 0 0">1 0 0 0 0 0; 1 1 0 0 0 0; 0 0 1 0 0 0; 0 1 0 1 0 0; 0 0 0 0 1 0; 0 0 0 0 0 1</matrix>
    <!-- S2 = I + {3<-1, 5<-3, 5<-4} -->
    <matrix leader="1 0 0 0 0 0">1 0 0 0 0 0; 0 1 0 0 0 0; 1 0 1 0 0 0; 0 0 0 1 0 0; 0 0 1 1 1 0; 0 0 0 0 0 1</matrix>
    <!-- S3 = I + {2<-3, 3<-2, 6<-5} -->
    <matrix leader="1 0 0 0 0 0">1 0 0 0 0 0; 0 1 1 0 0 0; 0 1 1 0 0 0; 0 0 0 1 0 0; 0 0 0 0 1 0; 0 0 0 0 1 1</matrix>
    <kc>1 0; 0 1</kc>
  </sensing>

  <!-- [PROP] 5.3: 1-2-3 wedge, lateral spacing 300 m, row spacing 259.8 m, centroid on the path -->
  <formation id="triangle6">
    <slot uav="1" along_m="346.4" cross_m="0"/>
    <slot uav="2" along_m="86.6" cross_m="150"/>
    <slot uav="3" along_m="86.6" cross_m="-150"/>
    <slot uav="4" along_m="-173.2" cross_m="300"/>
    <slot uav="5" along_m="-173.2" cross_m="0"/>
    <slot uav="6" along_m="-173.2" cross_m="-300"/>
  </formation>

  <!-- [PROP] 5.4 set A: ingress west to east, local (-4500, 1500), (-1500, 1800), (1500, 1000), (4500, 300) m -->
  <route id="A" name="Ingress (west to east, north-central corridor)" closed="false" speed_mps="30">
    <waypoint lon_deg="69.13512" lat_deg="34.55117"/>
    <waypoint lon_deg="69.16780" lat_deg="34.55388"/>
    <waypoint lon_deg="69.20048" lat_deg="34.54667"/>
    <waypoint lon_deg="69.23316" lat_deg="34.54035"/>
  </route>
  <!-- [PROP] 5.4 set B: egress east to west, local (4500, -4000), (1500, -3800), (-1500, -3300), (-4500, -2800) m -->
  <route id="B" name="Egress (east to west, southern corridor)" closed="false" speed_mps="30">
    <waypoint lon_deg="69.23316" lat_deg="34.50159"/>
    <waypoint lon_deg="69.20048" lat_deg="34.50340"/>
    <waypoint lon_deg="69.16780" lat_deg="34.50790"/>
    <waypoint lon_deg="69.13512" lat_deg="34.51241"/>
  </route>

  <!-- Seed 6: search, converge and loiter on the targets, then formation flight along the routes -->
  <mission>
    <phase kind="search" until="area_searched"/>
    <phase kind="loiter" duration_s="120"/>
    <phase kind="formation" route="A" formation="triangle6"/>
    <phase kind="formation" route="B" formation="triangle6"/>
  </mission>

  <!-- [PROP] 1, 2, 6: planner and control settings (the pydantic defaults, written out) -->
  <planner period_s="1" safety_margin_m="100" heading_limit_deg="70" index="length"
           sensing_range_m="3000" uav_separation_m="150"/>
  <control lookahead_m="150" consensus_gain_per_s="0.2" correction_max_mps="10" loiter_radius_m="450"/>
</scenario>
