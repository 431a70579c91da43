<?xml version="1.0" encoding="UTF-8"?>
<!-- Kabul formation route A (algorithms.md 5.4 set A, [PROP]): ingress west to east along the
     north-central corridor, local (-4500, 1500), (-1500, 1800), (1500, 1000), (4500, 300) m,
     flown by the 5.3 triangle of six UAVs. -->
<route xmlns="urn:uastb:route:1" name="Kabul route A" closed="false" speed_mps="30">
  <waypoint lon_deg="69.13512" lat_deg="34.55117" alt_m="1000"/>
  <waypoint lon_deg="69.16780" lat_deg="34.55388" alt_m="1000"/>
  <waypoint lon_deg="69.20048" lat_deg="34.54667" alt_m="1000"/>
  <waypoint lon_deg="69.23316" lat_deg="34.54035" alt_m="1000"/>
  <formation ref="triangle6"/>
</route>
