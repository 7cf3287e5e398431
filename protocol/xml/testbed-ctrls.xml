<?xml version="1.0"?>
<!--
  testbed-ctrls.xml: controls for one aircraft of the swarm-UAV testbed, FlightGear generic protocol.
  Direction: input (FlightGear, or the testbed's fdm_server, reads these datagrams).
  Copy into $FG_ROOT/Protocol/ (or run `testbed fg install`) and use it, for example, as
    fgfs [dash][dash]generic=socket,in,10,127.0.0.1,5600,udp,testbed-ctrls
  ([dash][dash] stands for two hyphens, which an XML comment cannot hold.)
  Every control is clipped to its min/max by FlightGear's own input rules.
  Binary mode, network byte order, no footer: one datagram is exactly the record.

  Lockstep scheme (the testbed's fdm_server; FlightGear itself ignores it):
    /testbed/lockstep/seq      step sequence number, a whole number carried as a double
                               (exact to 2^53; the int type would pass through float32 and lose
                               precision above 2^24). The server takes 0 to 2^53 - 1 only; any
                               other value (a fraction, a negative, 2^53 or more, which cannot be
                               counted past) is dropped, counted as "bad_number".
    /testbed/lockstep/episode  episode number, a whole-number double with the same range.
  Ownership (both modes): the aircraft belongs to one sender (host and port). The first accepted
  datagram makes its sender the owner; in lockstep only a datagram that starts a new episode can.
  Datagrams from any other sender are dropped, counted as "not_owner". A new client takes over
  with the management request reset or claim ("owner": "host:port", or "next" for whoever starts
  the next episode), or by sending once the owner has been silent for the server's
  owner timeout (5 s by default; in lockstep such a takeover starts a new episode).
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
  <input>
   <binary_mode>true</binary_mode>
   <byte_order>network</byte_order>
   <chunk>
    <name>aileron</name>
    <node>/controls/flight/aileron</node>
    <type>float</type>
    <min>-1</min>
    <max>1</max>
   </chunk> <!-- right stick positive -->
   <chunk>
    <name>elevator</name>
    <node>/controls/flight/elevator</node>
    <type>float</type>
    <min>-1</min>
    <max>1</max>
   </chunk> <!-- stick back negative (FlightGear sign) -->
   <chunk>
    <name>rudder</name>
    <node>/controls/flight/rudder</node>
    <type>float</type>
    <min>-1</min>
    <max>1</max>
   </chunk> <!-- right pedal positive -->
   <chunk>
    <name>aileron-trim</name>
    <node>/controls/flight/aileron-trim</node>
    <type>float</type>
    <min>-1</min>
    <max>1</max>
   </chunk>
   <chunk>
    <name>elevator-trim</name>
    <node>/controls/flight/elevator-trim</node>
    <type>float</type>
    <min>-1</min>
    <max>1</max>
   </chunk>
   <chunk>
    <name>rudder-trim</name>
    <node>/controls/flight/rudder-trim</node>
    <type>float</type>
    <min>-1</min>
    <max>1</max>
   </chunk>
   <chunk>
    <name>flaps</name>
    <node>/controls/flight/flaps</node>
    <type>float</type>
    <min>0</min>
    <max>1</max>
   </chunk> <!-- 0 retracted, 1 full -->
   <chunk>
    <name>throttle</name>
    <node>/controls/engines/engine/throttle</node>
    <type>float</type>
    <min>0</min>
    <max>1</max>
   </chunk>
   <chunk>
    <name>mixture</name>
    <node>/controls/engines/engine/mixture</node>
    <type>float</type>
    <min>0</min>
    <max>1</max>
   </chunk>
   <chunk>
    <name>brake-left</name>
    <node>/controls/gear/brake-left</node>
    <type>float</type>
    <min>0</min>
    <max>1</max>
   </chunk>
   <chunk>
    <name>brake-right</name>
    <node>/controls/gear/brake-right</node>
    <type>float</type>
    <min>0</min>
    <max>1</max>
   </chunk>
   <chunk>
    <name>brake-parking</name>
    <node>/controls/gear/brake-parking</node>
    <type>float</type>
    <min>0</min>
    <max>1</max>
   </chunk>
   <chunk>
    <name>seq</name>
    <node>/testbed/lockstep/seq</node>
    <type>double</type>
   </chunk> <!-- lockstep step sequence number -->
   <chunk>
    <name>episode</name>
    <node>/testbed/lockstep/episode</node>
    <type>double</type>
   </chunk> <!-- lockstep episode number -->
  </input>
 </generic>
</PropertyList>
