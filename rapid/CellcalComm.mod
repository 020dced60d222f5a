MODULE CellcalComm
  ! cellcal line protocol v1 (docs/protocol.md): one request, one reply, each within
  ! 80 characters with its newline; every reply checked for OK or ERR.
  ! Roles (docs/rapid.md): ccServerRole TRUE, the controller listens on ccPort and
  ! cellcal connects (the report's laser-tool set-up); FALSE, the controller connects
  ! to cellcal at ccDaemonAddress:ccPort (its U-tool set-up). ERR_SOCK_CLOSED and
  ! ERR_SOCK_TIMEOUT are handled by reconnecting, as 4.2.3.1 does.
  ! Pose reports: the I/O interrupt on ccTickSignal (a 50 Hz pulse) sends the flange
  ! pose with the controller's clock in ms, modulo 10000000.
  PERS bool ccServerRole := FALSE;
  PERS string ccOwnAddress := "192.168.125.1";
  PERS string ccDaemonAddress := "192.168.125.4";
  PERS num ccPort := 1025;
  PERS num ccTimeout := 10;
  PERS num ccMaxRetries := 5;
  PERS string ccTickSignal := "diCcTick";
  VAR socketdev ccListen;
  VAR socketdev ccSock;
  VAR signaldi ccTick;
  VAR intnum ccPoseInt;
  VAR clock ccClock;
  VAR string ccReply := "";
  VAR string ccLine := "";
  VAR bool ccReporting := FALSE;
  VAR num ccRetries := 0;
  VAR pos ccPos;
  VAR orient ccOrient;

  PROC CcOpen()
    CcConnect;
    ClkReset ccClock;
    ClkStart ccClock;
    AliasIO ccTickSignal, ccTick;
    IDelete ccPoseInt;
    CONNECT ccPoseInt WITH CcPoseTrap;
    ISignalDI ccTick, 1, ccPoseInt;
    ISleep ccPoseInt;
    ccReporting := FALSE;
    CcRequest "HELLO 1", "OK HELLO 1";
  ENDPROC

  PROC CcConnect()
    SocketClose ccSock;
    IF ccServerRole THEN
      SocketClose ccListen;
      SocketCreate ccListen;
      SocketBind ccListen, ccOwnAddress, ccPort;
      SocketListen ccListen;
      SocketAccept ccListen, ccSock \Time:=WAIT_MAX;
    ELSE
      SocketCreate ccSock;
      SocketConnect ccSock, ccDaemonAddress, ccPort \Time:=ccTimeout;
    ENDIF
    ccRetries := 0;
  ERROR
    IF ERRNO = ERR_SOCK_TIMEOUT OR ERRNO = ERR_SOCK_CLOSED THEN
      ccRetries := ccRetries + 1;
      IF ccRetries > ccMaxRetries THEN
        TPWrite "cellcal: no connection, giving up";
        RAISE;
      ENDIF
      TPWrite "cellcal: connecting again";
      WaitTime 2;
      SocketClose ccSock;
      SocketCreate ccSock;
      RETRY;
    ENDIF
  ENDPROC

  PROC CcClose()
    ISleep ccPoseInt;
    ccReporting := FALSE;
    CcExchange "BYE";
    SocketClose ccSock;
    IF ccServerRole SocketClose ccListen;
  ENDPROC

  PROC CcExchange(string line)
    VAR string chunk;
    VAR num nl;
    IF ccReporting ISleep ccPoseInt;
    SocketSend ccSock \Str:=line + "\0A";
    ccReply := "";
    nl := 0;
    WHILE nl = 0 DO
      SocketReceive ccSock \Str:=chunk \Time:=ccTimeout;
      ccReply := ccReply + chunk;
      nl := StrFind(ccReply, 1, "\0A");
      IF nl > StrLen(ccReply) nl := 0;
    ENDWHILE
    ccReply := StrPart(ccReply, 1, nl - 1);
    IF ccReporting IWatch ccPoseInt;
  ERROR
    IF ERRNO = ERR_SOCK_CLOSED OR ERRNO = ERR_SOCK_TIMEOUT THEN
      ! cellcal discards a run whose session ends: reconnect, then report the step as
      ! failed so that the caller stops without applying anything.
      TPWrite "cellcal: link lost, reconnecting";
      CcConnect;
      CcExchangeOnce "HELLO 1";
      ccReply := "ERR 430 link lost; reconnected, the run was discarded";
      IF ccReporting IWatch ccPoseInt;
      RETURN;
    ENDIF
  ENDPROC

  PROC CcExchangeOnce(string line)
    VAR string chunk;
    SocketSend ccSock \Str:=line + "\0A";
    SocketReceive ccSock \Str:=chunk \Time:=ccTimeout;
  ENDPROC

  FUNC bool CcStarts(string text, string prefix)
    IF StrLen(text) < StrLen(prefix) RETURN FALSE;
    RETURN StrPart(text, 1, StrLen(prefix)) = prefix;
  ENDFUNC

  PROC CcRequest(string line, string expect)
    CcExchange line;
    IF CcStarts(ccReply, "ERR") OR NOT CcStarts(ccReply, expect) THEN
      TPWrite "cellcal refused: " + line;
      TPWrite ccReply;
      CcExchange "ABORT";
      TPWrite "cellcal: run aborted, nothing applied";
      CcClose;
      EXIT;
    ENDIF
  ENDPROC

  PROC CcRequestPos(string line, INOUT pos value)
    CcRequest line, "OK [";
    IF NOT StrToVal(StrPart(ccReply, 4, StrLen(ccReply) - 3), value) THEN
      TPWrite "cellcal: not a pos: " + ccReply;
      CcExchange "ABORT";
      CcClose;
      EXIT;
    ENDIF
  ENDPROC

  PROC CcRequestOrient(string line, INOUT orient value)
    CcRequest line, "OK [";
    IF NOT StrToVal(StrPart(ccReply, 4, StrLen(ccReply) - 3), value) THEN
      TPWrite "cellcal: not an orient: " + ccReply;
      CcExchange "ABORT";
      CcClose;
      EXIT;
    ENDIF
  ENDPROC

  FUNC bool CcFinish()
    CcExchange "FINISH";
    IF CcStarts(ccReply, "OK DONE") RETURN TRUE;
    TPWrite "cellcal: result refused, not applied";
    TPWrite ccReply;
    RETURN FALSE;
  ENDFUNC

  PROC CcReportOn()
    ccReporting := TRUE;
    IWatch ccPoseInt;
  ENDPROC

  PROC CcReportOff()
    ISleep ccPoseInt;
    ccReporting := FALSE;
  ENDPROC

  PROC CcPoseNow()
    IF ccReporting ISleep ccPoseInt;
    CcSendPose;
    IF ccReporting IWatch ccPoseInt;
  ENDPROC

  PROC CcSendPose()
    VAR robtarget p;
    VAR num t;
    VAR string chunk;
    p := CRobT(\Tool:=tool0 \WObj:=wobj0);
    t := Round(ClkRead(ccClock \HighRes) * 1000) MOD 10000000;
    ccLine := "P " + NumToStr(t, 0) + " " + NumToStr(p.trans.x, 3) + " ";
    ccLine := ccLine + NumToStr(p.trans.y, 3) + " " + NumToStr(p.trans.z, 3) + " ";
    ccLine := ccLine + NumToStr(p.rot.q1, 6) + " " + NumToStr(p.rot.q2, 6) + " ";
    ccLine := ccLine + NumToStr(p.rot.q3, 6) + " " + NumToStr(p.rot.q4, 6);
    SocketSend ccSock \Str:=ccLine + "\0A";
    SocketReceive ccSock \Str:=chunk \Time:=ccTimeout;
  ERROR
    IF ERRNO = ERR_SOCK_CLOSED OR ERRNO = ERR_SOCK_TIMEOUT THEN
      RETURN;
    ENDIF
  ENDPROC

  TRAP CcPoseTrap
    CcSendPose;
  ENDTRAP
ENDMODULE
