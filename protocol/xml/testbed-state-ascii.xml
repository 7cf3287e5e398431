<?xml version="1.0"?>
<!--
  testbed-state-ascii.xml: state of one aircraft of the swarm-UAV testbed, FlightGear generic protocol.
  Direction: output (FlightGear, or the testbed's fdm_server, sends these datagrams).
  Copy into $FG_ROOT/Protocol/ (or run `testbed fg install`) and use it, for example, as
    fgfs [dash][dash]generic=socket,out,30,127.0.0.1,5601,udp,testbed-state-ascii
  ([dash][dash] stands for two hyphens, which an XML comment cannot hold.)
  Units are FlightGear's property units: deg, ft, kt, ft/s; p/q/r-body as FlightGear
  publishes them (see fdm_server/properties.py for the declared unit of each).
  ASCII mode: comma-separated fields, one line per datagram, ended by a newline.

  Lockstep scheme (the testbed's fdm_server; FlightGear itself ignores it):
    /testbed/lockstep/seq      step sequence number, a whole number carried as a double
                               (exact to 2^53; the int type would pass through float32 and lose
                               precision above 2^24).
    /testbed/lockstep/episode  episode number, also a whole-number double.
  In lockstep mode the server compares each control datagram's (episode, seq) with the last one
  it applied:
    * a new episode number (any value different from the current one and from the episode
      that just ended) first resets the aircraft to the initial conditions last set on the
      management channel, then applies the controls and steps; the seq of that datagram starts
      the new episode. A late datagram of the episode that just ended is dropped as "old", so a
      client never returns to its previous episode number (counting up is the simple rule);
    * same episode, seq greater than the last: apply the controls, advance exactly N physics
      frames (N = frames per step, 12 by default), reply with one state datagram at once;
    * same episode, seq equal to the last: no physics; the last state datagram is sent again
      (this is how a client recovers a lost reply: it resends the same datagram);
    * same episode, seq lower than the last: dropped (a late duplicate), counted as "old".
  The state protocol echoes both numbers, so a reply can be matched to its request.
  In realtime mode both numbers are applied as ordinary properties and echoed as received.
-->
<PropertyList>
 <generic>
  <output>
   <binary_mode>false</binary_mode>
   <var_separator>,</var_separator>
   <line_separator>newline</line_separator>
   <chunk>
    <name>elapsed-sec</name>
    <node>/sim/time/elapsed-sec</node>
    <type>double</type>
    <format>%.6f</format>
   </chunk>
   <chunk>
    <name>latitude-deg</name>
    <node>/position/latitude-deg</node>
    <type>double</type>
    <format>%.9f</format>
   </chunk>
   <chunk>
    <name>longitude-deg</name>
    <node>/position/longitude-deg</node>
    <type>double</type>
    <format>%.9f</format>
   </chunk>
   <chunk>
    <name>altitude-ft</name>
    <node>/position/altitude-ft</node>
    <type>double</type>
    <format>%.3f</format>
   </chunk>
   <chunk>
    <name>altitude-agl-ft</name>
    <node>/position/altitude-agl-ft</node>
    <type>float</type>
    <format>%.3f</format>
   </chunk>
   <chunk>
    <name>roll-deg</name>
    <node>/orientation/roll-deg</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>pitch-deg</name>
    <node>/orientation/pitch-deg</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>heading-deg</name>
    <node>/orientation/heading-deg</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>alpha-deg</name>
    <node>/orientation/alpha-deg</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>side-slip-deg</name>
    <node>/orientation/side-slip-deg</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>p-body</name>
    <node>/orientation/p-body</node>
    <type>float</type>
    <format>%.5f</format>
   </chunk>
   <chunk>
    <name>q-body</name>
    <node>/orientation/q-body</node>
    <type>float</type>
    <format>%.5f</format>
   </chunk>
   <chunk>
    <name>r-body</name>
    <node>/orientation/r-body</node>
    <type>float</type>
    <format>%.5f</format>
   </chunk>
   <chunk>
    <name>speed-north-fps</name>
    <node>/velocities/speed-north-fps</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>speed-east-fps</name>
    <node>/velocities/speed-east-fps</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>speed-down-fps</name>
    <node>/velocities/speed-down-fps</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>uBody-fps</name>
    <node>/velocities/uBody-fps</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>vBody-fps</name>
    <node>/velocities/vBody-fps</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>wBody-fps</name>
    <node>/velocities/wBody-fps</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>airspeed-kt</name>
    <node>/velocities/airspeed-kt</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>groundspeed-kt</name>
    <node>/velocities/groundspeed-kt</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>vertical-speed-fps</name>
    <node>/velocities/vertical-speed-fps</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>left-aileron-pos-norm</name>
    <node>/surface-positions/left-aileron-pos-norm</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>right-aileron-pos-norm</name>
    <node>/surface-positions/right-aileron-pos-norm</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>elevator-pos-norm</name>
    <node>/surface-positions/elevator-pos-norm</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>rudder-pos-norm</name>
    <node>/surface-positions/rudder-pos-norm</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>flap-pos-norm</name>
    <node>/surface-positions/flap-pos-norm</node>
    <type>float</type>
    <format>%.4f</format>
   </chunk>
   <chunk>
    <name>rpm</name>
    <node>/engines/engine/rpm</node>
    <type>float</type>
    <format>%.1f</format>
   </chunk>
   <chunk>
    <name>running</name>
    <node>/engines/engine/running</node>
    <type>bool</type>
    <format>%d</format>
   </chunk>
   <chunk>
    <name>seq</name>
    <node>/testbed/lockstep/seq</node>
    <type>double</type>
    <format>%.0f</format>
   </chunk>
   <chunk>
    <name>episode</name>
    <node>/testbed/lockstep/episode</node>
    <type>double</type>
    <format>%.0f</format>
   </chunk>
  </output>
 </generic>
</PropertyList>
