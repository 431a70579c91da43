<?xml version="1.0" encoding="UTF-8"?>
<!-- Kabul closed formation loop (algorithms.md 5.4, N = 8, not monotone in x, [PROP]):
     local (-4000, 800), (-1000, 600), (2000, 900), (2900, 2400), (2000, 4000), (-1000, 4200),
     (-4000, 4000), (-5000, 2400) m, converted with lon = 69.184143 + x/91798.7 and
     lat = 34.537651 + y/110932.1 (5.4). Periodic spline, minimum radius about 1.5 km. -->
<route xmlns="urn:uastb:route:1" name="Kabul loop" closed="true" speed_mps="30">
  <waypoint lon_deg="69.140569" lat_deg="34.544863"/>
  <waypoint lon_deg="69.173250" lat_deg="34.543060"/>
  <waypoint lon_deg="69.205930" lat_deg="34.545764"/>
  <waypoint lon_deg="69.215734" lat_deg="34.559286"/>
  <waypoint lon_deg="69.205930" lat_deg="34.573709"/>
  <waypoint lon_deg="69.173250" lat_deg="34.575512"/>
  <waypoint lon_deg="69.140569" lat_deg="34.573709"/>
  <waypoint lon_deg="69.129676" lat_deg="34.559286"/>
  <formation ref="triangle6"/>
</route>
